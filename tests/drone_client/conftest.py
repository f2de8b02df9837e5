from pathlib import Path

import pytest

# Real AR.Drone 2.0 captures (navdata, PaVE/H.264 video), copied from shared/fixtures/ardrone
# so that a bare checkout tests against them too.
FIXTURES = Path(__file__).resolve().parent / "fixtures"


@pytest.fixture
def fixture_bytes():
    def read(name: str) -> bytes:
        path = FIXTURES / name
        assert path.is_file(), f"AR.Drone fixture {path} is missing"
        return path.read_bytes()
    return read
