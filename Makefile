# One command each on a fresh machine: the targets create .venv and install the package.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed-dev
export NUMBA_CACHE_DIR := $(CURDIR)/$(VENV)/numba-cache
export MPLBACKEND := Agg

.PHONY: demo test fuzz bench report lint install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,can,mdf,live,cluster,track]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/maglev-spd demo --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2

# the command-line fuzz suite with ten times the examples of `make test` (several minutes)
fuzz: $(STAMP)
	$(BIN)/python -m pytest -q -s tests/test_cli_fuzz.py --hypothesis-profile=fuzz

bench: $(STAMP)
	$(BIN)/python bench/run_all.py --out bench/results.json

# docs/validation.md and the README's results from the bench outputs in bench/ (no re-run)
report: $(STAMP)
	$(BIN)/python tools/validation_report.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

clean:
	rm -rf $(VENV) out build dist .pytest_cache .mypy_cache
