# Two commands on a fresh machine:  make run  (set up + main job)   make test  (set up + tests)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
EXTRAS ?= dev,sweep,analysis,peers,browser,ray
ARGS   ?=

.PHONY: setup run test test-browser test-slow lint bench clean

# The venv is (re)built whenever pyproject.toml changes.
$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[$(EXTRAS)]'
	touch $@

setup: $(VENV)/.installed

run: setup
	$(PY) -m hopper_rl.run $(ARGS)

test: setup
	$(PY) -m ruff check .
	$(PY) -m pytest $(ARGS)

# End-to-end check in a real headless Chromium (needs Debian's chromium: apt-get install -y chromium)
test-browser: setup
	$(PY) -m pytest -m browser $(ARGS)

# Long learning checks
test-slow: setup
	$(PY) -m pytest -m slow $(ARGS)

lint: setup
	$(PY) -m ruff check .

bench: setup
	$(PY) benchmarks/env_speed.py --out benchmarks/results/env_speed.md

clean:
	rm -rf $(VENV) outputs multirun .pytest_cache .ruff_cache
