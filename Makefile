# Set-up and the two commands of the README. Everything installs from pyproject.toml.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: install demo test lint bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

install: $(BIN)/.installed

## demo: install, then the main job (a design printed, its parameter file and figure written)
demo: install
	mkdir -p out
	$(BIN)/design-gains --mode acrobatic --ts-ms 10 --out out/acrobatic-10ms.params \
	    --plot out/design-acrobatic-10ms.png

## test: install, lint, run the test suite
test: install
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check .

bench: install
	$(BIN)/python benchmarks/bench_design.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis
