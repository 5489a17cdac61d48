# Two entry points for a fresh machine with Python 3.11+: `make run` (the library and the embedded service:
# extra [service]) and `make test` (everything: extra [test] = service, distributed, plots, client and the tools).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PORT   ?= 8000
HOST   ?= 127.0.0.1

.PHONY: run test install install-test bench openapi lock clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[service]'
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

run: install
	$(BIN)/locomotion serve --host $(HOST) --port $(PORT)

test: install-test
	$(BIN)/python -m pytest -q

# The bench extra (the PyPI readers bvh and bvhio, compared against in bench_bvh) on top of the test
# extra (bench_service drives the server with the e2e helpers); run_all.py runs every bench/bench_*.py.
$(VENV)/.installed-bench: pyproject.toml $(VENV)/.installed-test
	$(BIN)/python -m pip install -q -e '.[bench]'
	touch $@

bench: $(VENV)/.installed-bench
	$(BIN)/python bench/run_all.py

openapi: install
	$(BIN)/python -m locomotion_service.openapi_export openapi/openapi.json

# requirements.lock: every runtime dependency of the service in both modes (the library, [service] and
# [distributed]) pinned with its hashes: what docker/Dockerfile installs. Rewrite it after changing the
# dependencies in pyproject.toml; pip-tools runs from a venv of its own.
LOCK_VENV := .venv-lock
lock:
	test -x $(LOCK_VENV)/bin/pip-compile || ($(PYTHON) -m venv $(LOCK_VENV) && $(LOCK_VENV)/bin/pip install -q "pip-tools>=7.4")
	$(LOCK_VENV)/bin/pip-compile --quiet --generate-hashes --allow-unsafe --strip-extras --build-deps-for wheel \
	    --extra service --extra distributed --no-emit-index-url --no-emit-find-links --output-file requirements.lock pyproject.toml

clean:
	rm -rf $(VENV) $(LOCK_VENV) var .pytest_cache
