# driftnav: `make run` installs and runs the demo, `make test` installs and runs every test.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)

.PHONY: install run test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	rm -f $(VENV)/.installed-* && touch $@

install: $(STAMP)

run: install
	$(BIN)/driftnav simulate --scenario demo --drifters 30 --side-branch 10

lint: install
	$(BIN)/ruff check app tests bench
	$(BIN)/ruff format --check app tests bench

test: lint
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python bench/reach.py
	$(BIN)/python bench/policy.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
