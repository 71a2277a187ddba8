# Set-up and entry points. Every target creates .venv in the repo if it is missing.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup paper test test-fast bench mutation clean

# ROS 2's rosidl-parser needs lark-parser 0.12, which installs into the same lark/ folder as
# fmpy's lark 1.x and may overwrite it (then importing lark warns: sre_parse is deprecated).
# lark 1.x parses rosidl's grammar too: its files win (the last install line).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,interop,parquet,ros2]'
	$(PY) -m pip install --quiet --force-reinstall --no-deps 'lark>=1.1.9'
	touch $(STAMP)

setup: $(STAMP)

## The main job: reproduce the paper (Table 1, Figures 5-8, report) into results/paper/.
paper: $(STAMP)
	$(VENV)/bin/wmr-cosim paper --out results/paper

## The whole test suite, slow tests included (this is what CI runs).
test: $(STAMP)
	$(PY) -m pytest -q

## Fast tests only.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

## Benchmarks: print numbers, assert nothing about time.
bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(PY) $$f || exit 1; done

## Mutation testing (not part of `test`): mutmut over components/ and the master's stepping, in a
## staged copy under build/mutation/ (tools/mutation.py says why); summary in build/mutation/summary.md.
## MUTATION_RUNS=components (or master) runs one of the two.
MUTATION_RUNS ?=
mutation: $(VENV)/.mutation-installed
	$(PY) tools/mutation.py $(MUTATION_RUNS)

$(VENV)/.mutation-installed: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,interop,parquet,mutation]'
	touch $@

clean:
	rm -rf build results .pytest_cache
