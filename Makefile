# The two commands of the README:
#   make run    regenerate, compile, simulate the paper's step scenario, print metrics, plot,
#               cross-compile the C controller for the myRIO and replay the run through it
#               under qemu-arm
#   make test   the whole test suite (and the check that generated/ is current)
# Each sets up what it needs: system packages (gcc) and a virtual environment.
PYTHON ?= python3
# PARAMS=my_platform.toml runs the main job for another platform: its code is
# generated into out/<name>/generated, the committed generated/ stays as it is.
PARAMS ?=
ifeq ($(strip $(PARAMS)),)
  PARAMS_ARG :=
  GEN        := generated
  RUN_OUT    := out/step
else
  PLATFORM   := $(basename $(notdir $(PARAMS)))
  PARAMS_ARG := --params $(PARAMS)
  GEN        := out/$(PLATFORM)/generated
  RUN_OUT    := out/$(PLATFORM)/step
endif
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: docs fuzz-link run test test-fast test-durations results bench board-bench hmi-latency link-attack mc-bench generate check clean system-deps mutants identify-figures edit-bench

system-deps:
	@./.ci/system-deps

$(STAMP): pyproject.toml constraints.txt | system-deps
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(STAMP)

run: $(STAMP)
	$(PY) -m modelgen summary $(PARAMS_ARG) --out $(GEN)
	$(PY) -m runtime_py sim step $(PARAMS_ARG) --generated $(GEN) --out $(RUN_OUT) --json $(RUN_OUT)/metrics.json
	$(PY) -m runtime_py replay $(RUN_OUT)/timeseries.csv --target myrio $(PARAMS_ARG) --generated $(GEN)

# the tiers (markers in pyproject.toml): `make test` runs every test, one
# worker per core, each test file on one worker (its module fixtures built
# once), the longest files first (tests/conftest.py); `make test-fast` leaves out the slow, qemu-arm, sanitizer, browser
# and package tiers: what to run after each edit
FAST := not slow and not qemu and not sanitize and not browser and not package
WORKERS := -n auto --dist loadfile --no-loadscope-reorder

test: $(STAMP)
	$(PY) -m modelgen check
	$(PY) -m pytest -q $(WORKERS)

test-fast: $(STAMP)
	$(PY) -m pytest -q $(WORKERS) -m "$(FAST)"

# the files' times that order `make test` (tests/file_durations.json), from a whole run
test-durations: $(STAMP)
	$(PY) -m pytest -q $(WORKERS) --junitxml=build/test-junit.xml
	$(PY) tests/durations.py build/test-junit.xml

bench: $(STAMP)
	$(PY) -m modelgen bench
	$(PY) -m runtime_py bench
	$(PY) -m runtime_py bench-c
	$(PY) -m runtime_py.bench.edit --all
	$(PY) -m runtime_py bench-loop

# not part of `make test`: every table of measured figures in the docs, rerun and written
# as docs/results/*.md, each page stamped (date, commit, machine, load, commands); tens of
# minutes. One page: .venv/bin/python -m runtime_py.report.results --only NAME
results: $(STAMP)
	$(PY) -m runtime_py.report.results

# not part of `make test`: the README's identification figures (about a minute)
identify-figures: $(STAMP)
	$(PY) tests/identify_figures.py

# not part of `make test`: `mc step --runs 200` on 1 and on 2 local workers (minutes)
mc-bench: $(STAMP)
	$(PY) -m runtime_py.studies.bench --runs 200

# the board program's loop latency at 100 Hz and 1 kHz, with and without SCHED_FIFO
board-bench: $(STAMP)
	$(PY) -m runtime_py board-bench

# the edit-to-result time of a parameter change: regenerate, every build, the first simulation
edit-bench: $(STAMP)
	$(PY) -m runtime_py.bench.edit --all

# the HMI over the link: telemetry rate and latency board send -> drawn in chromium, E-stop times
hmi-latency: $(STAMP)
	$(PY) tests/hmi_latency.py

# the link under attack: E-stop latency without and under a flood of forged datagrams
link-attack: $(STAMP)
	$(PY) tests/link_attack.py

# not part of `make test`: every mutant rebuilds what it touches
mutants: $(STAMP)
	$(PY) tests/mutants/run.py

# the documentation site (mkdocs.yml, docs/) into build/site; any warning is an error
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir build/site

generate: $(STAMP)
	$(PY) -m modelgen generate $(PARAMS_ARG) --out $(GEN)

check: $(STAMP)
	$(PY) -m modelgen check $(PARAMS_ARG) --out $(GEN)

clean:
	rm -rf build out .pytest_cache

# not part of `make test`: the link decoder under libFuzzer, >= 1e7 inputs (clang)
FUZZ_RUNS ?= 10000000
fuzz-link: system-deps
	@mkdir -p build/fuzz
	clang -std=c99 -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
	  -I runtime_c/apps/board/link -I generated -I runtime_c/third_party/libsodium/include runtime_c/tests/fuzz/fuzz_link.c \
	  runtime_c/apps/board/link/link.c runtime_c/apps/board/link/link_mac.c runtime_c/third_party/libsodium/src/*.c \
	  -o build/fuzz/fuzz_link
	@mkdir -p build/fuzz/corpus
	$(PYTHON) -c "import json; [open('build/fuzz/corpus/' + v['type'], 'wb').write(bytes.fromhex(v['hex'])) for v in json.load(open('runtime_c/tests/board/link/link_vectors.json'))['vectors']]"
	build/fuzz/fuzz_link -runs=$(FUZZ_RUNS) -max_len=1100 build/fuzz/corpus 2>&1 | tail -n 3
	@echo "fuzz-link: $(FUZZ_RUNS) inputs, no crash, no sanitizer report"
