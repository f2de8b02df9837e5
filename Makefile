VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup run test bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# A real NAVREN-RL training session in the hallway: router, sim and server on loopback.
run: setup
	$(VENV)/bin/navren train --arena hallway --data-dir data --session hallway-$$(date +%Y%m%d-%H%M%S)

test: setup
	$(PY) -m pytest -q

bench: setup
	$(VENV)/bin/navren bench loop --json reports/bench-loop.json

clean:
	rm -rf $(VENV) build *.egg-info
