# driftnav: `make run` installs and serves the web app, `make test` installs and runs every test.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)

# The browser app (frontend/, TypeScript + Vite) is built into frontend/dist, which the API
# serves at /. `npm ci` reruns only when the lockfile changes, the build only when a source
# does. Until frontend/package.json exists there is nothing to build and the steps are skipped.
FRONTEND := frontend
ifneq ($(wildcard $(FRONTEND)/package.json),)
FRONTEND_DEPS    := $(FRONTEND)/node_modules/.driftnav-npm-ci
FRONTEND_BUILD   := $(FRONTEND)/dist/index.html
FRONTEND_SOURCES := $(shell find $(FRONTEND) \( -name node_modules -o -name dist \) -prune \
                      -o -type f -print)
endif

.PHONY: install frontend frontend-test kernels run test test-core lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	rm -f $(VENV)/.installed-* && touch $@

$(FRONTEND_DEPS): $(FRONTEND)/package-lock.json
	.ci/ensure-node
	npm ci --prefix $(FRONTEND) --no-audit --no-fund
	touch $@

$(FRONTEND_BUILD): $(FRONTEND_DEPS) $(FRONTEND_SOURCES)
	.ci/ensure-node
	npm run build --prefix $(FRONTEND)
	touch $@

frontend: $(FRONTEND_BUILD)

# The browser app's unit tests (vitest).
frontend-test: frontend
	$(if $(FRONTEND_BUILD),npm test --prefix $(FRONTEND))

install: $(STAMP) frontend

# The solvers' numba kernels, compiled once into numba's cache (about a minute on a fresh
# install, seconds after) instead of by each solver process of the first start.
kernels: $(STAMP)
	$(BIN)/driftnav compile

# Migrates the database, seeds the demo mission and prints the URL to open (it carries a
# local admin token, so the browser app opens logged in).
run: install kernels
	$(BIN)/driftnav serve --local-admin

lint: $(STAMP)
	$(BIN)/ruff check app tests bench
	$(BIN)/ruff format --check app tests bench

# Both targets run on both cores with pytest-xdist; tests/conftest.py says which tests share a
# worker (the shared Dask scheduler, the browser tests' server, costly module fixtures) and
# hands out the longest first, so the order xdist would pick is turned off.
PYTEST_PARALLEL := -n 2 --dist loadgroup --no-loadscope-reorder

# The tests use a real PostgreSQL and Dask (.ci/services), Debian's chromium for the browser
# tests (tests/ui) and Debian's nginx for the scale-out test (tests/deploy). The Python install
# (one core: pip works on one package at a time) and the browser app's install, build and unit
# tests run side by side. The app's modules are then byte-compiled: where
# PYTHONDONTWRITEBYTECODE is set (this machine sets it) no process caches them, and each of
# the servers, CLIs and solver processes the tests start would compile what it imports from
# source. The solvers' kernels compile (`driftnav compile`, log in .venv/compile.log) while
# the code is linted and the services start, so that no test process compiles one itself: on
# a fresh clone the first test to run the `fast` solver took 113 s instead of 8 s. The
# services are stopped again whatever happens; the target's status is that of the tests (or 1
# if only stopping the services failed).
test:
	@$(MAKE) --no-print-directory -j2 $(STAMP) frontend-test
	@trap 'status=$$?; [ -z "$$compiling" ] || kill $$compiling 2>/dev/null; \
	  .ci/services down || [ $$status -ne 0 ] || status=1; exit $$status' EXIT; \
	trap 'exit 130' INT TERM; \
	$(BIN)/python -m compileall -q -j 0 app || exit; \
	$(BIN)/driftnav compile > $(VENV)/compile.log 2>&1 & compiling=$$!; \
	$(MAKE) --no-print-directory lint && .ci/ensure-chromium && .ci/ensure-nginx \
	  && .ci/services up || exit; \
	wait $$compiling || { cat $(VENV)/compile.log; echo "driftnav compile failed"; exit 1; }; \
	compiling=; eval "$$(.ci/services env)" && $(BIN)/python -m pytest $(PYTEST_PARALLEL)

# The quick loop: the lint and the core tests (tests/core: no services, no browser, no
# frontend build) on both cores.
test-core: lint
	$(BIN)/python -m pytest $(PYTEST_PARALLEL) tests/core

bench: install
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]'
	$(BIN)/python bench/reach.py
	$(BIN)/python bench/policy.py
	$(BIN)/python bench/download.py
	$(BIN)/python bench/ingest.py

clean:
	.ci/services down
	rm -rf $(VENV) .pytest_cache .ruff_cache .ci/.state $(FRONTEND)/node_modules $(FRONTEND)/dist
