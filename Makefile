# uhi-sim: set up, run the demo, test, benchmark.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test test-all bench clean

$(BIN)/uhi-sim: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,bench,distributed,heat]'
	@touch $@

setup: $(BIN)/uhi-sim

demo: setup
	$(BIN)/uhi-sim run configs/demo.yaml

test: setup
	$(BIN)/python -m pytest -q

test-all: setup
	$(BIN)/python -m pytest -q -m ''

# every benchmark at its quick preset (a few minutes on 2 cores), then the docs' tables from the
# result files (benchmarks/results/, docs/performance.md, docs/accuracy.md)
BENCHES := throughput buffers frame workers thermal sky_directions gothenburg canopy_gothenburg
bench: setup
	for b in $(BENCHES); do $(BIN)/python -m benchmarks.$$b --quick || exit 1; done
	$(BIN)/uhi-sim bench accuracy --quick
	$(BIN)/python -m benchmarks.report --collect outputs/bench

clean:
	rm -rf outputs/* $(VENV)
