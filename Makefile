VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup browser run lint test test-unit bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# A real NAVREN-RL training session in the hallway: router, sim and server on loopback.
run: setup
	$(VENV)/bin/navren train --arena hallway --data-dir data --session hallway-$$(date +%Y%m%d-%H%M%S)

# The browser test needs chromium: installed here where it is missing (scripts/ensure-chromium.sh).
browser:
	bash scripts/ensure-chromium.sh

# Lint with the rules in pyproject.toml ([tool.ruff]): pyflakes, pycodestyle, bugbear, pyupgrade.
lint: setup
	$(VENV)/bin/ruff check .

test: setup browser
	$(PY) -m pytest -q

# The fast run (about 50 s on 2 cores): the tests that start no process, open no Zenoh session,
# drive no browser and train nothing long (markers in pyproject.toml). --unit fails a test that
# starts a process or opens a session without its marker (tests/support/navren_testing.py).
test-unit: setup
	$(PY) -m pytest -q --unit -m "not process and not bus and not browser and not slow"

bench: setup
	$(VENV)/bin/navren bench loop --json reports/bench-loop.json

clean:
	rm -rf $(VENV) build *.egg-info
