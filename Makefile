# driftnav: `make run` installs and serves the web app, `make test` installs and runs every test.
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

# Migrates the database, seeds the demo mission and prints the URL to open with a local admin token.
run: install
	$(BIN)/driftnav serve --local-admin

lint: install
	$(BIN)/ruff check app tests bench
	$(BIN)/ruff format --check app tests bench

# The tests use a real PostgreSQL and Dask (.ci/services). They are stopped again whatever
# happens; the target's status is pytest's (or 1 if only stopping them failed).
test: lint
	@trap 'status=$$?; .ci/services down || [ $$status -ne 0 ] || status=1; exit $$status' EXIT; \
	trap 'exit 130' INT TERM; \
	.ci/services up && eval "$$(.ci/services env)" && $(BIN)/python -m pytest

bench: install
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python bench/reach.py
	$(BIN)/python bench/policy.py
	$(BIN)/python bench/download.py
	$(BIN)/python bench/ingest.py

clean:
	.ci/services down
	rm -rf $(VENV) .pytest_cache .ruff_cache .ci/.state
