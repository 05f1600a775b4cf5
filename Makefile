# The two commands of the quick start: `make demo` and `make test`.
# Both create the virtual environment .venv on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= build

.PHONY: demo test test-fast bench venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	@echo "== identify: fit Q of maglev1 from a synthetic open-circuit log (true Q = 0.5 V s/m)"
	$(BIN)/python examples/generate_q_log.py $(OUT)/logs/maglev1 --q 0.5 --k3 680
	$(BIN)/maglevctl identify $(OUT)/logs/maglev1.h5 --plant plants/triple_maglev.yaml --actuator maglev1 \
		--plot $(OUT)/plots/identify_maglev1.png
	@echo "== the paper's Experiment 1 and controller (32): one maglev with the integral weight (read by the report)"
	mkdir -p $(OUT)/single
	$(BIN)/maglevctl design-local plants/single_maglev.yaml -o $(OUT)/single/design.h5 --json > $(OUT)/single/design_local.json
	$(BIN)/maglevctl simulate plants/single_maglev.yaml $(OUT)/single/design.h5 --scenario single \
		-o $(OUT)/traces/single.h5 --plots $(OUT)/plots/single
	$(BIN)/maglevctl pipeline plants/triple_maglev.yaml -o $(OUT)

# Two workers, one test file each at a time (pytest-xdist --dist loadfile): a file's module and
# session fixtures are built once per worker that runs it.  Files go out in collection order, which
# tests/conftest.py sorts slowest first (--no-loadscope-reorder keeps that order; xdist would
# otherwise sort by the number of tests).
TEST_WORKERS ?= 2

test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow"

bench: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(OUT) .pytest_cache
