# Quick start (README): `make fly` sets up and runs the main job; `make test` sets up and runs the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup fly test test-fast bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

fly: $(STAMP)
	$(PY) -m agent.demo

test: $(STAMP)
	$(PY) -m pytest

test-fast: $(STAMP)    # the edit-test loop: no processes started (pytest -m "not integration"); CI runs all
	$(PY) -m pytest -m "not integration" -q

bench: $(STAMP)
	$(PY) bench/bench_sitl.py

clean:
	rm -rf $(VENV) build *.egg-info
