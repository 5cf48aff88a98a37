# The two commands of the README:
#   make run    regenerate, compile, simulate the paper's step scenario, print metrics, plot,
#               cross-compile the C controller for the myRIO and replay the run through it
#               under qemu-arm
#   make test   the whole test suite (and the check that generated/ is current)
# Each sets up what it needs: system packages (gcc) and a virtual environment.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test bench generate check clean system-deps

system-deps:
	@./.ci/system-deps

$(STAMP): pyproject.toml constraints.txt | system-deps
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(STAMP)

run: $(STAMP)
	$(PY) -m modelgen summary
	$(PY) -m runtime_py sim step --out out/step --json out/step/metrics.json
	$(PY) -m runtime_py replay out/step/timeseries.csv --target myrio

test: $(STAMP)
	$(PY) -m modelgen check
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m modelgen bench
	$(PY) -m runtime_py bench
	$(PY) -m runtime_py bench-c

generate: $(STAMP)
	$(PY) -m modelgen generate

check: $(STAMP)
	$(PY) -m modelgen check

clean:
	rm -rf build out .pytest_cache
