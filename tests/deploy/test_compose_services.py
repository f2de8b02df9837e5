"""Each service's command, healthcheck and wiring, checked with the project's own parsers."""

import ipaddress
import re
import subprocess
import sys
from importlib.metadata import version

import pytest
from compose_file import ROOT, environment, interpolate, load

import drone_client.__main__ as drone_main
import sim_client.__main__ as sim_main
from protocol.bus import BusSettings
from server.cli.main import build_parser
from server.panel.security import Guard
from server.panel.settings import PanelSettings
from server.cli.probe import expand_hostname
from server.runtime.procs import endpoint_port

NAVREN_IMAGES = ("navren-server", "navren-client")


@pytest.fixture(scope="module")
def services():
    return interpolate(load(), {})["services"]


def parse_navren(argv: list[str]):
    """argv as the `navren` entry point parses it: sim and drone hand over to the clients' parsers."""
    if argv[0] == "sim":
        return sim_main.build_parser().parse_args(argv[1:])
    if argv[0] == "drone":
        return drone_main.build_parser().parse_args(argv[1:])
    return build_parser().parse_args(argv)


def navren_services(services) -> dict:
    return {n: s for n, s in services.items() if s["image"].split(":")[0] in NAVREN_IMAGES}


def test_every_navren_command_and_healthcheck_parses(services):
    parsed = {}
    for name, svc in navren_services(services).items():
        parsed[name] = parse_navren(svc["command"])
        test = svc["healthcheck"]["test"]
        assert test[0] == "CMD" and test[1] == "navren", f"{name}: healthcheck {test}"
        parse_navren(test[2:])
    assert set(parsed) == {"access", "server", "sim", "trainer", "drone"}
    assert parsed["server"].command == "panel" and parsed["trainer"].command == "autotrain"
    assert parsed["access"].command == "access" and parsed["access"].vehicles == "drone0"
    assert parsed["sim"].arena == "hallway"


def test_a_bad_command_would_fail(services):
    with pytest.raises(SystemExit):
        parse_navren(["sim", "--arena", "hallway", "--vehicel", "x"])
    with pytest.raises(SystemExit):
        parse_navren(["panel", "--hots", "0.0.0.0"])


def test_router_is_zenohd_of_the_projects_zenoh_version(services):
    router = services["router"]
    image, tag = router["image"].split(":")
    assert image == "eclipse/zenoh"
    assert tag.split(".")[:2] == version("eclipse-zenoh").split(".")[:2]
    assert 'eclipse-zenoh==1.10.*' in (ROOT / "pyproject.toml").read_text() and tag.startswith("1.10.")
    cmd = router["command"]
    assert "--no-multicast-scouting" in cmd
    listen = cmd[cmd.index("-l") + 1]
    assert listen.startswith("tcp/0.0.0.0:")
    # Everyone on the compose network reaches the router where it listens.
    port = endpoint_port(listen)[1]
    for name, svc in services.items():
        router_env = svc.get("environment", {}).get("NAVREN_ROUTER")
        if router_env and svc.get("network_mode") != "host":
            assert router_env == f"tcp/router:{port}", name


def test_panel_is_exposed_only_on_host_loopback_and_needs_its_token(services, tmp_path):
    server = services["server"]
    assert server["ports"] == ["127.0.0.1:8000:8000"]
    args = parse_navren(server["command"])
    env = environment(server, {})
    token_file = tmp_path / "panel-token"
    s = PanelSettings(host=args.host, port=args.port, token_file=token_file)
    assert env["NAVREN_PANEL_TOKEN_FILE"] == "/data/panel-token"
    assert any(v.endswith(":/data") for v in server["volumes"])
    guard = Guard.from_settings(s)
    assert args.host == "0.0.0.0" and guard.token and not guard.generated
    assert token_file.read_text().strip() == guard.token and token_file.stat().st_mode & 0o077 == 0
    # The trainer reads the same file from the same volume, read-only.
    trainer = services["trainer"]
    assert environment(trainer, {})["NAVREN_PANEL_TOKEN_FILE"] == env["NAVREN_PANEL_TOKEN_FILE"]
    assert "navren-data:/data:ro" in trainer["volumes"]
    assert PanelSettings(token_file=token_file).token == guard.token  # a restart keeps the token


def test_publish_addresses_come_from_the_environment():
    services = interpolate(load(), {"PANEL_PUBLISH": "0.0.0.0:9000"})["services"]
    assert services["server"]["ports"] == ["0.0.0.0:9000:8000"]


def test_trainer_starts_once_everything_is_healthy(services):
    deps = services["trainer"]["depends_on"]
    assert deps == {s: {"condition": "service_healthy"} for s in ("router", "server", "sim")}
    assert "http://server:8000" in services["trainer"]["command"]


def test_sim_scales_with_a_distinct_vehicle_id_per_replica(services, monkeypatch):
    sim = services["sim"]
    assert "container_name" not in sim and "ports" not in sim and "hostname" not in sim
    template = parse_navren(sim["command"]).vehicle
    probe = parse_navren(sim["healthcheck"]["test"][2:])
    ids = set()
    for host in ("3f2a9c1b7d20", "a01b2c3d4e5f", "77e0d1c2b3a4", "0c0ffee0c0de"):
        monkeypatch.setenv("HOSTNAME", host)
        ids.add(sim_main.vehicle_id(template))
        assert expand_hostname(probe.vehicle) == sim_main.vehicle_id(template)  # the healthcheck asks for itself
    assert len(ids) == 4
    monkeypatch.setenv("HOSTNAME", "x" * 70)
    with pytest.raises(ValueError, match="1-64"):
        sim_main.vehicle_id(template)


def test_drone_profile_uses_the_host_network_and_the_published_router(services):
    drone = services["drone"]
    assert drone["profiles"] == ["drone"] and drone["network_mode"] == "host"
    args = parse_navren(drone["command"])
    assert args.host == "192.168.1.1" and (args.at_port, args.navdata_port, args.video_port) == (5556, 5554, 5555)
    router = drone["environment"]["NAVREN_ROUTER"]
    host, port = endpoint_port(router)
    assert ipaddress.ip_address(host).is_loopback
    assert f"127.0.0.1:{port}:7447" in services["router"]["ports"]
    assert BusSettings(router=router).router == router


@pytest.mark.process  # a fresh interpreter without the server's packages
def test_client_image_runs_its_verbs_without_the_server_dependencies():
    """The client image installs docker/client-requirements.txt only: the CLI, sim and drone
    entry points and the probe must import with torch, fastapi and the rest absent."""
    pyproject = (ROOT / "pyproject.toml").read_text()
    deps = re.search(r"dependencies = \[(.*?)\]", pyproject, re.S).group(1)
    declared = re.findall(r'"([^"]+)"', deps)
    client = [ln for ln in (ROOT / "docker" / "client-requirements.txt").read_text().splitlines()
              if ln and not ln.startswith("#")]
    assert set(client) <= set(declared), "client requirements must be pyproject's own specifiers"
    modules = {"torch": "torch", "fastapi": "fastapi", "uvicorn": "uvicorn", "safetensors": "safetensors",
               "websockets": "websockets", "tensorboard": "tensorboard", "prometheus-client": "prometheus_client",
               "pyarrow": "pyarrow", "onnxruntime": "onnxruntime"}
    left_out = {re.split(r"[=<>]", d)[0] for d in declared} - {re.split(r"[=<>]", c)[0] for c in client}
    assert left_out == set(modules), f"map these to modules: {left_out - set(modules)}"
    code = ("import sys\n"
            f"for m in {sorted(modules.values())!r}: sys.modules[m] = None\n"
            "import sim_client.__main__, drone_client.__main__, server.cli.autotrain, server.cli.probe\n"
            "from server.cli.main import build_parser\n"
            "build_parser().parse_args(['probe', 'vehicle', 'sim-{hostname}'])\n"
            "build_parser().parse_args(['autotrain', '--panel', 'http://server:8000'])\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_the_bus_has_access_control_and_each_service_its_role(services):
    router = services["router"]
    assert router["command"][:2] == ["-c", "/bus/router.json5"]
    assert router["depends_on"]["access"]["condition"] == "service_completed_successfully"
    roles = {"server": "server", "sim": "sims", "drone": "vehicle-drone0"}
    for name, user in roles.items():
        env = services[name]["environment"]
        assert env["NAVREN_USER"] == user and env["NAVREN_PASSWORD_FILE"] == f"/bus/{user}.password", name
        assert "navren-bus:/bus:ro" in services[name]["volumes"], name
    assert "NAVREN_USER" not in services["trainer"]["environment"]  # it speaks HTTP to the panel only
