# Two-command setup:  `make test` (or `make study`) builds .venv on first use.
PYTHON ?= python3
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: .venv study test test-fast bench clean distclean

# Create the venv if missing; (re)install whenever pyproject.toml is newer than the stamp.
.venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -e '.[test]'
	touch $@

study: .venv
	$(VENV)/bin/topomod run study/seed.toml

test: .venv
	$(VPY) -m pytest

test-fast: .venv
	$(VPY) -m pytest -m "not slow"

bench: .venv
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
