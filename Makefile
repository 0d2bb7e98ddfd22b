# railsweep: `make test` and `make study` work on a fresh clone; both build .venv when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test test-all test-slow study venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $(STAMP)

venv: $(STAMP)

# the quick tier (under 10 min on 2 cores with a cold Numba cache); the full tier adds the long
# validation runs and process-level fault tests marked `slow` (run it before a release)
test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" $(PYTEST_ARGS)

test-all: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_ARGS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow $(PYTEST_ARGS)

study: $(STAMP)
	$(BIN)/railsweep run studies/quick.toml
	$(BIN)/railsweep report results/quick.zarr -o results/quick_report

clean:
	rm -rf $(VENV) results
