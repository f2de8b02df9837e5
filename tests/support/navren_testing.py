"""Fixtures shared by the test packages (a pytest plugin, `-p navren_testing`): a real Zenoh router."""

import subprocess
import sys

import pytest

from server.procs import free_port, stop_all, wait_port


@pytest.fixture
def router(tmp_path):
    """A real eclipse-zenoh router process on a loopback port chosen free now."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "router.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "server", "router", "--listen", endpoint],
                            stdout=log, stderr=subprocess.STDOUT)
    wait_port("127.0.0.1", port, proc=proc)
    yield endpoint
    stop_all([proc])
