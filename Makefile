# railsweep: `make test` and `make study` work on a fresh clone; both build .venv when needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# processes compiling the kernels at once, and the pytest-xdist workers of the tests
JOBS ?= 2

.PHONY: test test-all test-slow study venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/railsweep compile --jobs $(JOBS)
	touch $(STAMP)

venv: $(STAMP)

# `make test`: the quick tier (under 10 min with the install on 2 cores and a cold Numba cache);
# `make test-all` adds the long validation runs and process-level fault tests marked `slow`
# (run it before a release). The kernels are compiled first (a no-op when the cache is warm),
# then the tests run in JOBS processes, one test file per process at a time.
PYTEST := $(BIN)/python -m pytest -q -n $(JOBS) --dist loadfile

test: $(STAMP)
	$(BIN)/railsweep compile --jobs $(JOBS)
	$(PYTEST) -m "not slow" $(PYTEST_ARGS)

test-all: $(STAMP)
	$(BIN)/railsweep compile --jobs $(JOBS)
	$(PYTEST) $(PYTEST_ARGS)

test-slow: $(STAMP)
	$(BIN)/railsweep compile --jobs $(JOBS)
	$(PYTEST) -m slow $(PYTEST_ARGS)

study: $(STAMP)
	$(BIN)/railsweep run studies/quick.toml
	$(BIN)/railsweep report results/quick.zarr -o results/quick_report

clean:
	rm -rf $(VENV) results
