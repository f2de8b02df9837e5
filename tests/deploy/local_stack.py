"""The compose stack as local processes: each service's own command and environment, in
dependency order, a `service_healthy` dependency awaited by running its own healthcheck.

What an engine would do differently is mapped, and only that: host names and container
ports to free loopback ports, named volumes and /tmp to folders, each replica's HOSTNAME
(Docker sets it to the container's name). The zenohd image is stood in for by eclipse-zenoh
in router mode (`python -m server router`), listening where the compose file says.
"""

import os
import secrets
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from compose_file import environment, interpolate, load

from navren_testing import wait_until
from server.runtime.procs import endpoint_port, free_port, wait_port


@dataclass
class Replica:
    service: str
    index: int
    argv: list[str]
    env: dict[str, str]
    log: Path
    proc: subprocess.Popen | None = None


@dataclass
class LocalStack:
    root: Path
    env: dict[str, str] = field(default_factory=dict)  # the user's shell / .env
    scale: dict[str, int] = field(default_factory=dict)
    replicas: list[Replica] = field(default_factory=list)

    def __post_init__(self):
        self.doc = interpolate(load(), self.env)
        self.services = {n: s for n, s in self.doc["services"].items() if not s.get("profiles")}
        # container port -> loopback port, per service (from `ports:` and the router's listen endpoint)
        self.ports = {name: {self._container_port(p): free_port() for p in svc.get("ports", [])}
                      for name, svc in self.services.items()}
        self.volumes = {v: self.root / "volumes" / v for v in self.doc.get("volumes", {})}

    @staticmethod
    def _container_port(spec: str) -> int:
        return int(spec.rsplit(":", 1)[1].split("/")[0])

    def loopback(self, service: str, container_port: int) -> str:
        return f"127.0.0.1:{self.ports[service][container_port]}"

    def rewrite(self, value: str, service: str, mounts: dict[str, Path]) -> str:
        for name, ports in self.ports.items():
            for cport, hport in ports.items():
                value = value.replace(f"{name}:{cport}", f"127.0.0.1:{hport}")
                if name == service:  # the container's own loopback and its bind address
                    value = value.replace(f"127.0.0.1:{cport}", f"127.0.0.1:{hport}")
                    value = value.replace(f"0.0.0.0:{cport}", f"127.0.0.1:{hport}")
        for target, folder in mounts.items():
            if value == target or value.startswith(target + "/"):
                value = str(folder) + value[len(target):]
        return "127.0.0.1" if value == "0.0.0.0" else value

    def _argv(self, args: list[str], service: str, mounts: dict[str, Path]) -> list[str]:
        out = [self.rewrite(a, service, mounts) for a in args]
        for i, a in enumerate(args[:-1]):  # `--port 8000`: the container's port, as one argument
            if a == "--port" and int(args[i + 1]) in self.ports.get(service, {}):
                out[i + 1] = str(self.ports[service][int(args[i + 1])])
        return out

    def _mounts(self, name: str, svc: dict) -> dict[str, Path]:
        mounts = {"/tmp": self.root / "tmp" / name}
        for v in svc.get("volumes", []):
            source, target = v.split(":")[:2]
            mounts[target] = self.volumes[source]
        for p in mounts.values():
            p.mkdir(parents=True, exist_ok=True)
        return mounts

    def _replicas(self, name: str) -> list[Replica]:
        svc = self.services[name]
        mounts = self._mounts(name, svc)
        out = []
        for i in range(1, self.scale.get(name, 1) + 1):
            env = {k: self.rewrite(v, name, mounts) for k, v in environment(svc, self.env).items()}
            env["HOSTNAME"] = secrets.token_hex(6)  # a container id, as Docker names containers
            if name == "router":
                listen = svc["command"][svc["command"].index("-l") + 1]
                argv = ["server", "router", "--listen", self.rewrite(listen, name, mounts)]
                if "-c" in svc["command"]:  # zenohd's configuration: the access control `access` wrote
                    argv += ["--config", self.rewrite(svc["command"][svc["command"].index("-c") + 1], name, mounts)]
            else:
                argv = ["server", *self._argv(svc["command"], name, mounts)]
            out.append(Replica(name, i, argv, env, self.root / "logs" / f"{name}-{i}.log"))
        return out

    def order(self) -> list[str]:
        done: list[str] = []

        def visit(n: str) -> None:
            if n not in done:
                for d, cond in self.services[n].get("depends_on", {}).items():
                    if d in self.services:
                        visit(d)
                    else:  # a service of a profile that is off
                        assert cond.get("required") is False, f"{n} requires {d}, which is not enabled"
                done.append(n)

        for n in self.services:
            visit(n)
        return done

    def healthcheck(self, rep: Replica, timeout_s: float) -> subprocess.CompletedProcess:
        svc = self.services[rep.service]
        test = self._argv(svc["healthcheck"]["test"], rep.service, self._mounts(rep.service, svc))
        assert test[:2] == ["CMD", "navren"], test
        return subprocess.run([sys.executable, "-m", "server", *test[2:]], env=self._process_env(rep),
                              capture_output=True, text=True, timeout=timeout_s)

    def wait_healthy(self, name: str, timeout_s: float = 120.0) -> None:
        for rep in (r for r in self.replicas if r.service == name):
            if name == "router":  # zenohd's own check (its REST API) has no stand-in: its port
                host, port = endpoint_port(rep.argv[rep.argv.index("--listen") + 1])
                wait_port(host, port, timeout_s=timeout_s, proc=rep.proc)
                continue
            self._wait_replica_healthy(rep, timeout_s)

    def _wait_replica_healthy(self, rep: Replica, timeout_s: float) -> None:
        last: list[subprocess.CompletedProcess] = []

        def healthy():
            assert rep.proc.poll() is None, f"{rep.service}-{rep.index} exited with {rep.proc.returncode}:\n{self.tail(rep)}"
            last[:] = [self.healthcheck(rep, timeout_s=60)]
            return last[0].returncode == 0

        wait_until(healthy, timeout_s, lambda: f"{rep.service}-{rep.index} healthy: {last[0].stderr if last else ''}",
                   poll_s=1.0)

    def _process_env(self, rep: Replica) -> dict[str, str]:
        base = {k: v for k, v in os.environ.items() if not k.startswith("NAVREN_")}
        return {**base, **rep.env}

    def up(self) -> None:
        (self.root / "logs").mkdir(parents=True, exist_ok=True)
        for name in self.order():
            for dep, cond in self.services[name].get("depends_on", {}).items():
                if dep in self.services and cond.get("condition") == "service_healthy":
                    self.wait_healthy(dep)
                if dep in self.services and cond.get("condition") == "service_completed_successfully":
                    for rep in (r for r in self.replicas if r.service == dep):
                        assert rep.proc.wait(120) == 0, f"{dep} failed:\n{self.tail(rep)}"
            for rep in self._replicas(name):
                rep.proc = subprocess.Popen([sys.executable, "-m", *rep.argv], env=self._process_env(rep),
                                            stdout=open(rep.log, "wb"), stderr=subprocess.STDOUT,
                                            start_new_session=True)
                self.replicas.append(rep)

    def down(self) -> dict[str, int]:
        """SIGTERM in reverse order, as `docker compose down`; each replica's exit code."""
        codes = {}
        for rep in reversed(self.replicas):
            if rep.proc.poll() is None:
                rep.proc.send_signal(signal.SIGTERM)
            grace = _seconds(self.services[rep.service].get("stop_grace_period", "10s"))
            try:
                rep.proc.wait(grace)
            except subprocess.TimeoutExpired:
                rep.proc.kill()  # what the engine does after the grace period
                rep.proc.wait()
            codes[f"{rep.service}-{rep.index}"] = rep.proc.returncode
        return codes

    def tail(self, rep: Replica, n: int = 15) -> str:
        return "\n".join(rep.log.read_text(errors="replace").splitlines()[-n:]) if rep.log.exists() else ""


def _seconds(spec: str) -> float:
    return float(spec[:-1]) * (60 if spec.endswith("m") else 1)
