"""Who may say what on the bus: Zenoh's own user/password authentication and access control.

Roles (docs/architecture.md, "Access control"):
- `server` (the trainer, the panel, `navren server`): everything under the prefix;
- `vehicle-<id>`: a named vehicle (drone0): only its own obs and telemetry, its own command
  subscription, queryables and liveliness token;
- `sims`: the scaled sim replicas, whose ids (sim-<container>) are not known in advance: the
  same, for any vehicle id starting with `sim-`.
Only the server role may publish a command. The router holds `users.txt` (Zenoh's
user:password dictionary); each role reads its own `<user>.password` (NAVREN_PASSWORD_FILE).
Credentials are generated on first use, owner-only, and kept.
"""

import json
import os
import secrets
from pathlib import Path

SERVER = "server"
SIMS = "sims"
ALL = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
       "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def vehicle_user(vid: str) -> str:
    return f"vehicle-{vid}"


def ensure_credentials(folder: Path, vehicles: list[str]) -> dict[str, str]:
    """{user: password} for the server, the sims and each named vehicle; made once, then read."""
    folder.mkdir(parents=True, exist_ok=True)
    users = {}
    for user in (SERVER, SIMS, *(vehicle_user(v) for v in vehicles)):
        f = folder / f"{user}.password"
        if not f.is_file():
            fd = os.open(f, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w") as out:
                out.write(secrets.token_urlsafe(24) + "\n")
        users[user] = f.read_text().strip()
    dictionary = folder / "users.txt"
    tmp = dictionary.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write("".join(f"{u}:{p}\n" for u, p in users.items()))
    tmp.replace(dictionary)
    return users


def _vehicle_rules(rid: str, prefix: str, vid: str) -> list[dict]:
    v, alive = f"{prefix}/vehicle/{vid}", f"{prefix}/alive/vehicle/{vid}"
    return [
        {"id": f"{rid}-out", "permission": "allow", "flows": ["ingress"], "key_exprs": [f"{v}/obs", f"{v}/telemetry"],
         "messages": ["put"]},
        # A publisher sends only where a subscriber is: it must hear of the server's subscriptions.
        {"id": f"{rid}-heard", "permission": "allow", "flows": ["egress"], "key_exprs": [f"{v}/obs", f"{v}/telemetry"],
         "messages": ["declare_subscriber"]},
        {"id": f"{rid}-serve", "permission": "allow", "flows": ["ingress"], "key_exprs": [f"{v}/cmd", f"{v}/info",
                                                                                          f"{v}/sim/**"],
         "messages": ["declare_subscriber", "declare_queryable", "reply"]},
        {"id": f"{rid}-in", "permission": "allow", "flows": ["egress"], "key_exprs": [f"{v}/cmd", f"{v}/info",
                                                                                      f"{v}/sim/**"],
         "messages": ["put", "query"]},
        {"id": f"{rid}-alive", "permission": "allow", "flows": ["ingress"], "key_exprs": [alive],
         "messages": ["liveliness_token"]},
        # Its own healthcheck (`navren probe vehicle`, with the vehicle's credentials) asks after it.
        {"id": f"{rid}-probe", "permission": "allow", "flows": ["ingress"], "key_exprs": [alive, f"{v}/info"],
         "messages": ["query", "liveliness_query"]},
        {"id": f"{rid}-probed", "permission": "allow", "flows": ["egress"], "key_exprs": [alive, f"{v}/info"],
         "messages": ["reply", "liveliness_token"]},
        # The drone lands when no server is alive: it watches the servers' tokens.
        {"id": f"{rid}-servers", "permission": "allow", "flows": ["ingress", "egress"],
         "key_exprs": [f"{prefix}/alive/server/**"],
         "messages": ["declare_liveliness_subscriber", "liveliness_token", "liveliness_query"]},
    ]


def access_control(prefix: str, vehicles: list[str]) -> dict:
    """The router's access_control section: deny by default, then each role's rules."""
    rules = [{"id": "server", "permission": "allow", "flows": ["ingress", "egress"], "messages": ALL,
              "key_exprs": [f"{prefix}/**"]}]
    subjects = [{"id": SERVER, "usernames": [SERVER]}, {"id": SIMS, "usernames": [SIMS]}]
    policies = [{"rules": ["server"], "subjects": [SERVER]}]
    for i, (user, vid) in enumerate([(SIMS, "sim-$*"), *((vehicle_user(v), v) for v in vehicles)]):
        rs = _vehicle_rules(f"v{i}", prefix, vid)
        rules += rs
        if user != SIMS:
            subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": [r["id"] for r in rs], "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_config(folder: Path, prefix: str, vehicles: list[str], listen: list[str]) -> dict:
    """A zenohd configuration (JSON5 is a superset of JSON): listen, no multicast, auth and ACL."""
    ensure_credentials(folder, vehicles)
    return {"mode": "router", "listen": {"endpoints": listen}, "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"dictionary_file": str(folder / "users.txt")}}},
            "access_control": access_control(prefix, vehicles)}


def write_router_config(folder: Path, prefix: str, vehicles: list[str], listen: list[str],
                        dictionary_path: str | None = None) -> Path:
    """`navren access init`: credentials and router.json5 in `folder`; `dictionary_path` is where the
    router will see users.txt (another mount point in a container)."""
    conf = router_config(folder, prefix, vehicles, listen)
    if dictionary_path:
        conf["transport"]["auth"]["usrpwd"]["dictionary_file"] = dictionary_path
    out = folder / "router.json5"
    out.write_text(json.dumps(conf, indent=1) + "\n")
    return out
