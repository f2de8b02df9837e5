// NAVREN panel page: plain JS, no build step. Talks only to /api/v1 of the panel that served it.
"use strict";
const API = "/api/v1";
const $ = (id) => document.getElementById(id);
const S = { vehicle: null, session: null, events: null, ws: null, arena: null, traj: [], crashes: [],
            episodes: [], q: [], losses: [], pose: null, loadingFrame: false, recording: true, vehicles: [],
            fleet: [], view: null };
window.navrenLatencies = [];  // ms from a step on the server to its event here (bench panel reads it)

function token() { return localStorage.getItem("navren-token") || ""; }
function say(text, ok) { const m = $("message"); m.textContent = text; m.className = ok ? "ok" : ""; }
const fmt = (x, d = 3) => (x === null || x === undefined) ? "–" : (typeof x === "number" ? x.toFixed(d) : x);

async function call(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (token()) headers.Authorization = "Bearer " + token();
  const r = await fetch(API + path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  if (r.status === 204) return null;
  const data = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(`${r.status}: ${data.detail || r.statusText}`);
  return data;
}

// -- vehicles and sessions ------------------------------------------------------------
async function refresh() {
  try {
    const h = await call("GET", "/health");
    $("health").textContent = `bus ${h.router} · ${h.vehicles} vehicle(s) · ${h.sessions} session(s)`;
    $("token-box").hidden = !h.token_required;
    renderVehicles(await call("GET", "/vehicles"));
    renderSessions(await call("GET", "/sessions"));
  } catch (e) { $("health").textContent = "panel unreachable: " + e.message; }
}

function renderVehicles(list) {
  const ul = $("vehicles");
  ul.innerHTML = "";
  S.vehicles = list;
  if (!list.length) { ul.innerHTML = '<li class="dim">none alive</li>'; showForm(null); return; }
  if (!S.vehicle || !list.some((v) => v.id === S.vehicle)) selectVehicle(list[0].id);
  showForm(list.find((v) => v.id === S.vehicle));
  for (const v of list) {
    const li = document.createElement("li");
    const i = v.info || {}, t = v.telemetry || {};
    li.textContent = `${v.id} · ${i.kind || "?"} ${i.arena || ""} · ${t.battery_pct !== undefined ? t.battery_pct.toFixed(0) + "%" : ""} ${t.state || ""}${v.flown_by ? " · flown by " + v.flown_by : ""}`;
    li.dataset.id = v.id;
    li.className = v.id === S.vehicle ? "sel" : "";
    li.onclick = () => { selectVehicle(v.id); refresh(); };
    ul.appendChild(li);
  }
}

// The new-session form names the vehicle and arena it is for, and shows that arena's budgets.
function showForm(v) {
  $("form-vehicle").textContent = v ? v.id : "none alive";
  $("form-arena").textContent = v ? ((v.info || {}).arena || `${(v.info || {}).kind || "?"} (no arena)`) : "–";
  const f = $("create-form");
  for (const k of ["n_expert", "m_pretrain", "n_online"]) f[k].placeholder = v && v.budget ? v.budget[k] : "";
}

async function selectVehicle(id) {
  if (S.vehicle === id) return;
  S.vehicle = id;
  S.arena = null;
  try { S.arena = await call("GET", `/vehicles/${id}/arena`); } catch (e) { S.arena = null; }
  drawTrajectory();
}

function renderSessions(list) {
  const sel = $("sessions");
  const ids = list.map((s) => s.id).join(",");
  if (sel.dataset.ids !== ids) {
    sel.innerHTML = "";
    for (const s of list) sel.add(new Option(s.id, s.id));
    sel.dataset.ids = ids;
  }
  if (S.session && !list.some((s) => s.id === S.session)) selectSession(null);
  if (!S.session && list.length) selectSession(list[list.length - 1].id);
  sel.value = S.session || "";
  const cur = list.find((s) => s.id === S.session);
  if (cur) showState(cur);
}

// A fleet's session: a camera picker and one row of state per vehicle.
function showFleet(vehicles) {
  const list = vehicles || [];
  if (JSON.stringify(list) === JSON.stringify(S.fleet)) return;
  S.fleet = list;
  if (!list.includes(S.view)) S.view = list[0] || null;
  $("fleet").hidden = list.length < 2;
  const sel = $("fleet-vehicle"), body = $("fleet-table").tBodies[0];
  sel.innerHTML = ""; body.innerHTML = "";
  for (const v of list) {
    sel.add(new Option(v, v));
    const tr = body.insertRow();
    tr.id = `fleet-${v}`;
    tr.insertCell().textContent = v;
    for (let i = 0; i < 5; i++) tr.insertCell().textContent = "–";
  }
  sel.value = S.view || "";
}
$("fleet-vehicle").onchange = (e) => { S.view = e.target.value; S.traj = []; S.pose = null; };

function showState(s) {
  showFleet(s.vehicles);
  $("session-state").textContent = `${s.id}: ${s.state}${s.phase ? " · " + s.phase : ""} · ${(s.vehicles || [s.vehicle]).join(", ")} · ` +
    `${s.config.method} method, ${s.config.expert_source} expert${s.error ? " · " + s.error : ""}`;
  $("session-state").dataset.state = s.state;
  $("estimator").textContent = s.depth_estimator;
  $("session-progress").textContent = progressText(s);
  if (s.phase === "pretrain" && s.loss !== null && s.loss !== undefined && S.lastPolledUpdates !== s.updates) {
    S.lastPolledUpdates = s.updates;  // no step events while pre-training: the loss comes from this poll
    S.losses.push(s.loss);
    drawCharts();
  }
  showOutputs(s);
}

function progressText(s) {
  if (s.state === "created") return `ready: expert ${s.n_expert} steps, pretrain ${s.m_pretrain} updates, online ${s.n_online} steps`;
  const loss = s.loss === null || s.loss === undefined ? "" : ` · loss ${s.loss.toFixed(4)}`;
  if (s.phase === "pretrain") return `pretrain ${Math.min(s.updates, s.m_pretrain)}/${s.m_pretrain} updates${loss}`;
  return `expert ${s.expert_points}/${s.n_expert} · online ${s.online_points}/${s.n_online} · ${s.updates} updates${loss}`;
}

// Links to what the session left (curves, checkpoint) and its quick evaluation.
function showOutputs(s) {
  const box = $("session-links"), links = s.links || {}, key = JSON.stringify([s.id, s.state, links]);
  if (box.dataset.key !== key) {
    box.dataset.key = key;
    box.innerHTML = "";
    for (const [name, href] of Object.entries(links)) {
      const a = document.createElement("a");
      a.href = href; a.target = "_blank"; a.textContent = name; a.id = `link-${name}`;
      box.appendChild(a);
    }
    if (links.checkpoint && !["starting", "running", "stopping"].includes(s.state)) {
      const b = document.createElement("button");
      b.id = "eval-btn"; b.textContent = "Evaluate";
      b.title = "greedy flights of the checkpoint from each start of the arena";
      b.onclick = async () => {
        try { await call("POST", `/sessions/${s.id}/evaluate`); say(`evaluating ${s.id}`, true); refresh(); }
        catch (err) { say(err.message); }
      };
      box.appendChild(b);
    }
  }
  const e = s.evaluation;
  $("session-eval").textContent = !e ? "" : e.state === "running" ? `evaluating in ${e.arena} (${e.max_steps}-step cap)…`
    : e.state === "failed" ? `evaluation failed: ${e.error}`
    : `greedy safe flight ${e.safe_flight_mean.toFixed(1)} ± ${e.safe_flight_std.toFixed(1)} m over ${e.flights} starts of ${e.arena}`;
}

async function selectSession(id) {
  if (S.session === id) return;
  if (S.events) S.events.close();
  if (S.ws) { S.ws.onclose = null; S.ws.close(); }
  Object.assign(S, { session: id, events: null, ws: null, traj: [], crashes: [], episodes: [], q: [], losses: [], pose: null,
                     fleet: [], view: null });
  $("fleet").hidden = true;
  $("sessions").value = id || "";
  showImages(false);
  if (!id) {
    $("session-state").textContent = "no session: pick a vehicle, then Create and Start";
    for (const k of ["session-progress", "session-links", "session-eval"]) $(k).textContent = "";
    $("estimator").textContent = "no session";
    return drawAll();
  }
  const [eps, tr] = await Promise.all([call("GET", `/sessions/${id}/episodes`), call("GET", `/sessions/${id}/trajectory`)]);
  S.episodes = eps;
  S.traj = tr.points;
  S.events = new EventSource(`${API}/sessions/${id}/events`);
  S.events.addEventListener("status", (m) => onStatus(JSON.parse(m.data)));
  S.events.addEventListener("episode", (m) => { S.episodes.push(JSON.parse(m.data)); drawCharts(); });
  S.events.addEventListener("crash", (m) => onCrash(JSON.parse(m.data)));
  S.events.addEventListener("place", (m) => onPlace(JSON.parse(m.data)));
  S.events.addEventListener("state", (m) => showState(JSON.parse(m.data)));
  drawAll();
}

$("sessions").onchange = (e) => selectSession(e.target.value);

$("create-form").onsubmit = async (e) => {
  e.preventDefault();
  if (!S.vehicle) return say("no vehicle alive to fly");
  const body = { vehicle: S.vehicle };
  for (const [k, v] of new FormData(e.target)) if (v !== "") body[k] = $("create-form")[k].type === "number" ? Number(v) : v;
  if (body.vehicles) body.vehicles = body.vehicles.split(",").map((x) => x.trim()).filter(Boolean);
  try {
    const s = await call("POST", "/sessions", body);
    say(`created ${s.id}`, true);
    await refresh();
    await selectSession(s.id);
  } catch (err) { say(err.message); }
};

for (const [btn, verb] of [["start-btn", "start"], ["stop-btn", "stop"]]) {
  $(btn).onclick = async () => {
    if (!S.session) return say("no session selected");
    try { showState(await call("POST", `/sessions/${S.session}/${verb}`)); say(`${verb}: ${S.session}`, true); }
    catch (err) { say(err.message); }
  };
}

$("delete-btn").onclick = async () => {
  if (!S.session || !confirm(`delete session ${S.session}? (its data stay in the store)`)) return;
  try { await call("DELETE", `/sessions/${S.session}`); say("deleted", true); selectSession(null); refresh(); }
  catch (err) { say(err.message); }
};

// -- live status ----------------------------------------------------------------------
// Training across places: the vehicle flies another arena from this episode on; its floor plan replaces the
// old one and the trajectory starts again there.
async function onPlace(ev) {
  if (ev.vehicle !== S.vehicle) return;
  S.traj = []; S.crashes = [];
  try { S.arena = await call("GET", `/vehicles/${ev.vehicle}/arena`); } catch (e) { S.arena = null; }
  drawTrajectory();
}

function onStatus(ev) {
  window.navrenLatencies.push(performance.timeOrigin + performance.now() - ev.t_ns / 1e6);
  if (window.navrenLatencies.length > 10000) window.navrenLatencies.shift();
  const row = $(`fleet-${ev.vehicle}`);
  if (row) [ev.phase, ev.episode, ev.action || "–", fmt(ev.reward), fmt(ev.d_c)].forEach((x, i) => { row.cells[i + 1].textContent = x; });
  $("expert").textContent = `${ev.expert_points}/${ev.n_expert}`;  // the session's, whichever vehicle
  $("online").textContent = `${ev.online_points}/${ev.n_online}`;
  $("updates").textContent = ev.updates;
  if (S.view && ev.vehicle !== S.view) return;  // the camera, windows and trajectory are the picked vehicle's
  $("phase").textContent = ev.phase;
  $("step").textContent = ev.step;
  $("episode").textContent = ev.episode;
  $("epsilon").textContent = fmt(ev.epsilon);
  $("reward").textContent = fmt(ev.reward);
  $("loss").textContent = fmt(ev.loss, 4);
  for (const k of ["d_l", "d_c", "d_r"]) $(k).textContent = fmt(ev[k]);
  $("updates").textContent = ev.updates;
  if (ev.loss !== null && ev.loss !== undefined && ev.updates !== S.lastEventUpdates) {
    S.lastEventUpdates = ev.updates;
    S.losses.push(ev.loss);
    if (S.losses.length > 4000) S.losses.splice(0, 2000);
  }
  $("action").textContent = ev.action || "–";
  $("expert").textContent = `${ev.expert_points}/${ev.n_expert}`;
  $("online").textContent = `${ev.online_points}/${ev.n_online}`;
  $("crashes").textContent = ev.virtual_crashes;
  $("collisions").textContent = ev.collisions;
  $("battery").textContent = ev.battery_pct === null ? "–" : ev.battery_pct.toFixed(0) + "%";
  $("estimator").textContent = ev.depth_estimator;
  S.recording = ev.recording;
  $("record-btn").classList.toggle("active", ev.recording);
  if (ev.q_values.length) S.q = ev.q_values;
  if (ev.pose) {
    if (S.pose && (ev.collisions > (S.pose.collisions || 0) || ev.episode !== S.pose.episode)) S.traj.push(null);
    S.traj.push([ev.pose.x, ev.pose.y]);
    S.pose = { ...ev.pose, collisions: ev.collisions, episode: ev.episode };
  }
  loadImages(ev);
  drawOverlay(ev.windows, ev);
  drawQ();
  drawCharts();
  drawTrajectory();
}

function onCrash(ev) {
  if (ev.pose) S.crashes.push([ev.pose.x, ev.pose.y]);
  else if (S.pose) S.crashes.push([S.pose.x, S.pose.y]);
  say(`${ev.kind} crash at step ${ev.step}`);
}

function loadImages(ev) {
  if (S.loadingFrame) return;  // never queue frames behind a slow one: skip to the newest
  S.loadingFrame = true;
  const base = `${API}/sessions/${S.session}`, n = ev.frame_seq, of = S.view ? `&vehicle=${encodeURIComponent(S.view)}` : "";
  const f = new Image(), d = new Image();
  let left = 2;
  const done = () => { if (--left === 0) S.loadingFrame = false; };
  f.onload = () => { $("frame").src = f.src; showImages(true); done(); };
  d.onload = () => { $("depth").src = d.src; done(); };
  f.onerror = d.onerror = done;
  f.src = `${base}/frame.jpg?seq=${n}${of}`;
  d.src = `${base}/depth.png?seq=${n}${of}`;
}

function showImages(live) {
  for (const k of ["frame", "depth"]) { $(k).hidden = !live; $(`${k}-none`).hidden = live; }
}

// -- drawing --------------------------------------------------------------------------
// The three reward windows, each labelled with its distance: d_l top-left, d_c bottom-centre,
// d_r top-right, so that the labels never overlap where the windows do.
function drawOverlay(win, ev) {
  const c = $("overlay"), g = c.getContext("2d");
  c.width = 320; c.height = 180;
  g.clearRect(0, 0, c.width, c.height);
  if (!win) return;
  const colors = { left: "#00c8ff", centre: "#5fd35f", right: "#ffa000" };
  const names = { left: "d_l", centre: "d_c", right: "d_r" };
  g.font = "bold 11px sans-serif";
  for (const [k, [x0, y0, x1, y1]] of Object.entries(win)) {
    g.strokeStyle = colors[k]; g.lineWidth = 2;
    g.strokeRect(x0 * c.width + 1, y0 * c.height + 1, (x1 - x0) * c.width - 2, (y1 - y0) * c.height - 2);
    const text = `${names[k]} ${ev && ev[names[k]] !== null && ev[names[k]] !== undefined ? ev[names[k]].toFixed(2) + " m" : ""}`;
    const w = g.measureText(text).width;
    const x = k === "left" ? x0 * c.width + 4 : k === "right" ? x1 * c.width - w - 4 : (x0 + x1) / 2 * c.width - w / 2;
    const y = k === "centre" ? y1 * c.height - 5 : y0 * c.height + 13;
    g.fillStyle = "rgba(0,0,0,0.6)"; g.fillRect(x - 2, y - 11, w + 4, 14);
    g.fillStyle = colors[k]; g.fillText(text, x, y);
  }
}

function drawQ() {
  const c = $("qbars"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  g.fillStyle = "#8fa3b8"; g.font = "11px sans-serif";
  g.fillText("Q-values", 4, 12);
  if (!S.q.length) return;
  const lo = Math.min(0, ...S.q), hi = Math.max(0.01, ...S.q), best = S.q.indexOf(Math.max(...S.q));
  const names = ["forward", "left", "right"], bw = (c.width - 20) / S.q.length, zero = 80 - 60 * (0 - lo) / (hi - lo);
  S.q.forEach((q, i) => {
    const y = 80 - 60 * (q - lo) / (hi - lo);
    g.fillStyle = i === best ? "#5fd35f" : "#4f79a8";
    g.fillRect(10 + i * bw + 6, Math.min(y, zero), bw - 12, Math.abs(zero - y) || 1);
    g.fillStyle = "#dde3ea";
    g.fillText(`${names[i] || i} ${q.toFixed(3)}`, 10 + i * bw + 6, 90);
  });
}

function drawLine(id, label, values, color) {
  const c = $(id), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  g.fillStyle = "#8fa3b8"; g.font = "11px sans-serif";
  const v = values.filter((x) => x !== null && x !== undefined);
  g.fillText(`${label}${v.length ? " · last " + v[v.length - 1].toFixed(3) : ""}`, 4, 12);
  if (v.length < 1) { g.fillText("none yet", 4, 40); return; }
  const lo = Math.min(...v), hi = Math.max(...v), span = hi - lo || 1, w = c.width - 12, h = c.height - 24;
  g.strokeStyle = g.fillStyle = color; g.lineWidth = 1.5; g.beginPath();
  values.forEach((x, i) => {
    if (x === null || x === undefined) return;
    const px = 6 + (values.length > 1 ? i * w / (values.length - 1) : w / 2), py = 18 + h - h * (x - lo) / span;
    i ? g.lineTo(px, py) : g.moveTo(px, py);
    g.fillRect(px - 1.5, py - 1.5, 3, 3);
  });
  g.stroke();
  g.fillStyle = "#8fa3b8";
  g.fillText(hi.toFixed(2), c.width - 40, 24); g.fillText(lo.toFixed(2), c.width - 40, c.height - 4);
}

function drawCharts() {
  drawLine("chart-reward", "return per episode", S.episodes.map((e) => e.return), "#5fd35f");
  const step = Math.max(1, Math.ceil(S.losses.length / 300));  // at most 300 points on 300 pixels
  drawLine("chart-loss", "TD loss per update", S.losses.filter((_, i) => i % step === 0), "#ffa000");
  drawLine("chart-distance", "distance m per episode", S.episodes.map((e) => e.distance_m), "#00c8ff");
}

function drawTrajectory() {
  const c = $("trajectory"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const a = S.arena, pts = S.traj.filter(Boolean);
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  if (a) for (const w of a.walls || []) { xs.push(w.from[0], w.to[0]); ys.push(w.from[1], w.to[1]); }
  g.fillStyle = "#8fa3b8"; g.font = "11px sans-serif";
  g.fillText(`trajectory${a ? " · " + a.name : " (no floor plan)"}`, 4, 12);
  if (!xs.length) return;
  const x0 = Math.min(...xs) - 0.5, y0 = Math.min(...ys) - 0.5, sx = Math.max(...xs) + 0.5 - x0, sy = Math.max(...ys) + 0.5 - y0;
  const k = Math.min((c.width - 10) / sx, (c.height - 22) / sy);
  const P = (x, y) => [5 + (x - x0) * k, c.height - 5 - (y - y0) * k];  // y up, as on the floor plan
  if (a) drawArena(g, a, P, k);
  g.strokeStyle = "#ffd166"; g.lineWidth = 1.5; g.beginPath();
  let last = null;
  for (const p of S.traj) {  // a step is 0.25 m: a longer jump is a restart, drawn as a gap
    if (!p) { last = null; continue; }
    const [px, py] = P(p[0], p[1]);
    last && Math.hypot(p[0] - last[0], p[1] - last[1]) < 1.0 ? g.lineTo(px, py) : g.moveTo(px, py);
    last = p;
  }
  g.stroke();
  g.fillStyle = "#ff4d4d";
  for (const [x, y] of S.crashes) { const [px, py] = P(x, y); g.fillRect(px - 3, py - 3, 6, 6); }
  if (S.pose) {
    const [px, py] = P(S.pose.x, S.pose.y), r = S.pose.yaw_deg * Math.PI / 180;
    g.strokeStyle = "#ffffff"; g.lineWidth = 2; g.beginPath(); g.moveTo(px, py);
    g.lineTo(px + 12 * Math.cos(r), py - 12 * Math.sin(r)); g.stroke();
  }
}

function drawArena(g, a, P, k) {
  for (const w of a.walls || []) {
    g.strokeStyle = w.glass ? "#6fb3ff" : "#9aa5b1"; g.lineWidth = w.glass ? 2 : 3;
    g.setLineDash(w.glass ? [5, 3] : []);
    g.beginPath(); g.moveTo(...P(...w.from)); g.lineTo(...P(...w.to)); g.stroke();
  }
  g.setLineDash([]);
  g.fillStyle = "#4a5563";
  for (const o of a.objects || []) {
    if (o.kind === "cylinder") {
      const [px, py] = P(o.center[0], o.center[1]);
      g.beginPath(); g.arc(px, py, o.radius * k, 0, 2 * Math.PI); g.fill();
      continue;
    }
    const r = (o.yaw_deg || 0) * Math.PI / 180, hx = o.size[0] / 2, hy = o.size[1] / 2;
    g.beginPath();
    [[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]].forEach(([x, y], i) => {
      const q = P(o.center[0] + Math.cos(r) * x - Math.sin(r) * y, o.center[1] + Math.sin(r) * x + Math.cos(r) * y);
      i ? g.lineTo(...q) : g.moveTo(...q);
    });
    g.fill();
  }
  g.fillStyle = "#ff6b6b";
  for (const s of a.starts || []) { const [px, py] = P(...s.xy); g.beginPath(); g.arc(px, py, 3, 0, 2 * Math.PI); g.fill(); }
}

function drawAll() { drawCharts(); drawQ(); drawTrajectory(); drawOverlay(null); }

// -- teleop ---------------------------------------------------------------------------
function teleopSocket() {
  if (S.ws && S.ws.readyState <= 1) return S.ws;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = token() ? "?token=" + encodeURIComponent(token()) : "";
  S.ws = new WebSocket(`${proto}://${location.host}${API}/sessions/${S.session}/teleop${q}`);
  S.ws.onmessage = (m) => {
    const msg = JSON.parse(m.data);
    if (msg.type === "error") say(msg.error);
    if (msg.type === "ack") $("teleop-state").textContent = `sent ${msg.cmd} · phase ${msg.phase} · recording ${msg.recording ? "on" : "off"}`;
  };
  return S.ws;
}

function teleop(cmd) {
  if (!S.session) return say("no session selected");
  if (cmd === "emergency" && !confirm("Emergency: cut the motors?")) return;
  const msg = cmd === "record" ? { cmd, on: !S.recording } : { cmd };
  const ws = teleopSocket();
  if (ws.readyState === 1) ws.send(JSON.stringify(msg));
  else ws.addEventListener("open", () => ws.send(JSON.stringify(msg)), { once: true });
}

document.querySelectorAll(".pad button").forEach((b) => { b.onclick = () => teleop(b.dataset.cmd); });
const KEYS = { ArrowUp: "forward", w: "forward", ArrowLeft: "left", a: "left", ArrowRight: "right", d: "right",
               " ": "hover", t: "takeoff", l: "land", e: "emergency", r: "record", n: "episode" };
document.addEventListener("keydown", (e) => {
  if (["INPUT", "SELECT", "TEXTAREA"].includes(document.activeElement.tagName) || e.ctrlKey || e.metaKey) return;
  const cmd = KEYS[e.key];
  if (cmd) { e.preventDefault(); teleop(cmd); }
});

$("token").value = token();
$("token").onchange = (e) => { localStorage.setItem("navren-token", e.target.value); refresh(); };
refresh();
setInterval(refresh, 2000);
drawAll();
