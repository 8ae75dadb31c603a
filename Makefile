# Quick start: `make demo` (the main job) and `make test`. Both create .venv if it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install models clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/plir demo

test: $(STAMP)
	$(BIN)/ruff check plir_twin tests experiments benchmarks
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q

models: $(STAMP)
	$(BIN)/python -m plir_twin.model --write

clean:
	rm -rf $(VENV) renders/demo .pytest_cache
