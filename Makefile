# Quick start (README): `make fly` sets up and runs the main job; `make test` sets up and runs the tests.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the package's bytecode, written once: pip install -e leaves compiling to each import, and where
# PYTHONDONTWRITEBYTECODE is set (as on these machines) every sitl-run and agent-fly compiled our
# sources again at start (~0.15-0.3 s each); compileall skips files whose .pyc is up to date
BYTECODE := $(PY) -m compileall -q sitl agent gcs_tools

.PHONY: setup fly test test-fast bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

fly: $(STAMP)
	$(BYTECODE)
	$(PY) -m agent.cli.demo

test: $(STAMP)
	$(BYTECODE)
	$(PY) -m pytest

test-fast: $(STAMP)    # the edit-test loop: no processes started (pytest -m "not integration"); CI runs all
	$(BYTECODE)
	$(PY) -m pytest -m "not integration" -q

bench: $(STAMP)
	$(BYTECODE)
	$(PY) bench/bench_sitl.py

clean:
	rm -rf $(VENV) build *.egg-info
	find sitl agent gcs_tools bench tests -name __pycache__ -prune -exec rm -rf {} +
