from pathlib import Path

import pytest

# The real AR.Drone 2.0 captures live in the shared folder beside the repository.
FIXTURES = Path(__file__).resolve().parents[3] / "shared" / "fixtures" / "ardrone"


@pytest.fixture
def fixture_bytes():
    def read(name: str) -> bytes:
        path = FIXTURES / name
        assert path.is_file(), f"AR.Drone fixture {path} is missing (shared/fixtures/ardrone beside the repo)"
        return path.read_bytes()
    return read
