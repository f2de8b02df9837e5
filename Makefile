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

# The fast run: no processes, bus, browser or long training (markers in tests/support/navren_testing.py).
test-unit: setup
	$(PY) -m pytest -q -m "not e2e and not slow"

bench: setup
	$(VENV)/bin/navren bench loop --json reports/bench-loop.json

clean:
	rm -rf $(VENV) build *.egg-info
