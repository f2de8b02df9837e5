import pytest

from server.cli import build_parser


def test_every_subcommand_parses():
    ap = build_parser()
    assert ap.parse_args(["router", "--listen", "tcp/127.0.0.1:7000"]).listen == "tcp/127.0.0.1:7000"
    a = ap.parse_args(["server", "--policy", "sl", "--steps", "5", "--router", "tcp/127.0.0.1:1"])
    assert (a.policy, a.steps, a.router) == ("sl", 5, "tcp/127.0.0.1:1")
    a = ap.parse_args(["up", "--arena", "sc_room", "--steps", "200"])
    assert (a.arena, a.steps, a.policy) == ("sc_room", 200, "expert")
    a = ap.parse_args(["bench", "loop", "--json", "out.json"])
    assert (a.bench, a.json, a.encoding) == ("loop", "out.json", "jpeg")


@pytest.mark.parametrize("argv", [["server", "--policy", "dqn"], ["up", "--steps", "many"], ["bench", "loop"], []])
def test_bad_arguments_exit_with_usage(argv, capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(argv)
    assert e.value.code == 2
    assert "usage: navren" in capsys.readouterr().err


def test_navren_sim_hands_its_options_to_the_sim_client():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "server", "sim", "--arena", "no_such_arena"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "unknown arena 'no_such_arena'" in r.stderr and "hallway" in r.stderr
    r = subprocess.run([sys.executable, "-m", "server", "sim", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--arena" in r.stdout and "--no-noise" in r.stdout


@pytest.mark.parametrize("verb,option", [(["drone"], "--host"), (["drone-emulator"], "--stamp"),
                                         (["bench", "drone", "--json", "x.json"], "--frames")])
def test_navren_drone_verbs_run_the_drone_client_modules(verb, option):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "server", *verb, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and option in r.stdout
    r = subprocess.run([sys.executable, "-m", "server", *verb, "--no-such-option"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "unrecognized arguments: --no-such-option" in r.stderr
