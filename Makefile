# Two-command setup:  `make study` and `make test` build .venv on first use.
#   make study  installs the package with what the study needs (editable, no test extras) and runs it;
#   make test   also installs the test extras and runs the whole suite.
PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TESTSTAMP := $(VENV)/.installed-test

.PHONY: .venv study test test-fast bench clean distclean

# Create the venv if missing; (re)install whenever pyproject.toml is newer than the stamp.
.venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -e .
	touch $@

$(TESTSTAMP): $(STAMP)
	$(VPY) -m pip install -e '.[test]'
	touch $@

study: $(STAMP)
	$(VENV)/bin/topomod run study/seed.toml

# The suite runs on every core (pytest-xdist): one worker per CPU, each test file on one worker, so that a
# module's fixtures (the seed records, the rendered figures) are built once.  TEST_WORKERS=0 runs it serially.
TEST_WORKERS ?= auto
PYTEST := $(VPY) -m pytest -n $(TEST_WORKERS) --dist loadfile

test: $(TESTSTAMP)
	$(PYTEST)

test-fast: $(TESTSTAMP)
	$(PYTEST) -m "not slow"

bench: $(STAMP)
	@set -e; for f in benchmarks/*.py; do \
	    [ -e "$$f" ] || continue; \
	    echo "== $$f"; $(VPY) "$$f"; \
	done

# Generated reports (all but reports/README.md) and caches; keeps .venv.
clean:
	find reports -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +
	find . -path ./$(VENV) -prune -o -path ./.git -prune -o \
	    -type d -name __pycache__ -prune -exec rm -rf {} +
	rm -rf .pytest_cache .hypothesis .coverage build dist *.egg-info

distclean: clean
	rm -rf $(VENV)
