# uhi-sim: set up, run the demo, test, benchmark.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-all bench clean

$(BIN)/uhi-sim: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,bench,distributed]'
	@touch $@

setup: $(BIN)/uhi-sim

demo: setup
	$(BIN)/uhi-sim run configs/demo.yaml

test: setup
	$(BIN)/python -m pytest -q

test-all: setup
	$(BIN)/python -m pytest -q -m ''

clean:
	rm -rf outputs/* $(VENV)
