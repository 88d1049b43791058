# The two set-up commands of the README:
#   make run   - install, then run the thesis pipeline on the data in raw/ (output in reports/)
#   make test  - install with test extras (and headless Chromium when missing), then run the fast
#                tests (everything not marked slow; 28 s measured on a quiet
#                2-core machine on 2026-12-24, 37 s with cold numba caches; 72-105 s on the slower machine of 2026-12-16; target 90 s)
#   make test-all - the same install, then every test, the slow physics checks included (CI)
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: run test test-all install install-test bench browser

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'

browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 || \
	    echo "warning: could not install chromium; browser tests will be skipped" >&2; }

run: install
	$(BIN)/trackaccel run pipelines/thesis.toml

test: install-test browser
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

test-all: install-test browser
	$(BIN)/python -m pytest -n 2 -q --durations=20

bench: install
	$(BIN)/python benchmarks/run_all.py
