# Quick start: `make demo` and `make test`, each complete on a fresh clone with only python3.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench samples clean fuzz

# setup.py builds the C fit (amtlog/_jointfit.c); a changed C file rebuilds it
$(STAMP): pyproject.toml setup.py amtlog/_jointfit.c
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	@# no pip upgrade: Python 3.11's own pip installs editable (PEP 660), and a failed install
	@# must stop make, not be hidden
	@# the optional engines' extras too: CI runs their tests (tests/test_dask.py)
	$(BIN)/python -m pip install -q -e '.[test,dask]'
	@# bytecode as an installed package has it (pip compiles on install; an editable one is
	@# compiled on first import, unless PYTHONDONTWRITEBYTECODE is set, as on this machine)
	$(BIN)/python -m compileall -q amtlog
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/amtlog estimate samples/new_clutch.mcap --bed samples/bed.toml

lint: $(STAMP)
	$(BIN)/ruff check amtlog tests benchmarks
	$(BIN)/ruff format --check amtlog tests benchmarks
	$(BIN)/mypy

# the whole suite, goldens included, on each joint-fit backend: the C one, then numpy (what a
# user without a C compiler gets)
test: lint
	$(BIN)/pytest
	AMTLOG_PURE_PYTHON=1 $(BIN)/pytest

# a seeded campaign of 10 000 cases through the real CLI (tests/fuzz/); FUZZ_ARGS to change
# it, e.g. make fuzz FUZZ_ARGS="--cases 50000 --seed 7"
FUZZ_ARGS ?= --cases 10000 --seed 1
fuzz: $(STAMP)
	$(BIN)/python tests/fuzz/campaign.py $(FUZZ_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

samples: $(STAMP)
	$(BIN)/python samples/make_samples.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache amtlog/*.so
