# The README's two commands: `make demo` and `make test`. Both set up .venv first.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/groundstation demo config/demo.toml

test: $(STAMP)
	$(BIN)/ruff check groundstation drivers sim tests
	$(BIN)/mypy
	$(BIN)/python -m tests.warm_caches > /dev/null
	$(BIN)/python -m pytest -m "not benchmark and not latency" -n 2 tests
	$(BIN)/python -m pytest -m "latency and not benchmark" -p no:xdist tests

lint: $(STAMP)
	$(BIN)/ruff check groundstation drivers sim tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m pytest -m benchmark -s -p no:xdist tests/benchmarks

clean:
	rm -rf $(VENV) build *.egg-info recordings
