import pytest

from server.cli.main import build_parser


def test_every_subcommand_parses():
    ap = build_parser()
    assert ap.parse_args(["router", "--listen", "tcp/127.0.0.1:7000"]).listen == "tcp/127.0.0.1:7000"
    a = ap.parse_args(["server", "--policy", "sl", "--steps", "5", "--router", "tcp/127.0.0.1:1"])
    assert (a.policy, a.steps, a.router) == ("sl", 5, "tcp/127.0.0.1:1")
    a = ap.parse_args(["up", "--arena", "sc_room", "--steps", "200"])
    assert (a.arena, a.steps, a.policy) == ("sc_room", 200, None)  # up flies the expert when none is given
    a = ap.parse_args(["bench", "loop", "--json", "out.json"])
    assert (a.bench, a.json, a.encoding) == ("loop", "out.json", "jpeg")


@pytest.mark.parametrize("argv", [["server", "--policy", "dqn"], ["up", "--steps", "many"], ["bench", "loop"], []])
def test_bad_arguments_exit_with_usage(argv, capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(argv)
    assert e.value.code == 2
    assert "usage: navren" in capsys.readouterr().err


@pytest.mark.process
def test_navren_sim_hands_its_options_to_the_sim_client():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "server", "sim", "--arena", "no_such_arena"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "unknown arena 'no_such_arena'" in r.stderr and "hallway" in r.stderr
    r = subprocess.run([sys.executable, "-m", "server", "sim", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--arena" in r.stdout and "--no-noise" in r.stdout


@pytest.mark.process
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


@pytest.mark.process
@pytest.mark.bus  # the second train starts a router before its sim fails
def test_train_names_a_bad_arena_at_once_and_a_sim_that_fails_with_its_log(tmp_path):
    import subprocess
    import sys
    import time

    from server.runtime.procs import free_port

    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "server", "train", "--arena", "hallwy", "--data-dir", str(tmp_path),
                        "--no-progress"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown arena 'hallwy'" in r.stderr and "'hallway'" in r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x"}')
    r = subprocess.run([sys.executable, "-m", "server", "train", "--arena", str(bad), "--data-dir", str(tmp_path),
                        "--no-progress", "--router", f"tcp/127.0.0.1:{free_port()}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "the sim exited with code 2" in r.stderr and "flight_height" in r.stderr, r.stderr
    assert str(tmp_path / "logs" / "sim.log") in r.stderr
    assert time.monotonic() - t0 < 30  # not the 60 s vehicle wait


@pytest.mark.process
def test_help_says_what_each_option_does_and_lists_the_arenas():
    import subprocess
    import sys

    def helptext(*verb):
        r = subprocess.run([sys.executable, "-m", "server", *verb, "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        return r.stdout, r.stderr

    out, _ = helptext("train")
    for needle in ("hallway, sc_room", "default: the arena's", "Q-network size", "seed of the learner",
                   "data points between checkpoints", "no progress bars"):
        assert needle in out, needle
    out, err = helptext("sim")
    assert out.startswith("usage: navren sim") and "hallway, sc_room" in out
    assert "pybullet build time" not in out + err and "argv[0]" not in out + err
    out, _ = helptext()
    assert "server v0" not in out
    out, _ = helptext("eval")
    assert "--json PATH" in out and "(default: 1000)" in out


@pytest.mark.process
def test_eval_prints_its_table_without_json():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "server", "eval", "--arena", "sc_room", "--method", "sl", "--max-steps",
                        "5"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "safe flight" in r.stdout and "distance m" in r.stdout
