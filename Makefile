# Two commands set everything up on a fresh machine with Python >= 3.11 and make:
#   make demo   create .venv, install, run the main job on the bundled sample
#   make test   create .venv, install with test extras, run ruff and pytest
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
TSTAMP := $(VENV)/.installed-test-stamp
DEMO   := demo-out

.PHONY: demo test test-slow lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	touch $@

$(TSTAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $@ $(STAMP)

demo: $(STAMP)
	PATH="$(CURDIR)/$(BIN):$$PATH" bash scripts/demo.sh $(DEMO)

lint: $(TSTAMP)
	$(BIN)/ruff check .

test: $(TSTAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

test-slow: $(TSTAMP)
	$(BIN)/python -m pytest -m slow

bench: $(STAMP)
	PATH="$(CURDIR)/$(BIN):$$PATH" bash benchmarks/run_all.sh

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache .ruff_cache
