# histloc: set-up, tests, demo, benchmarks. `make help` lists the targets.
#
# Everything runs from the project's own virtualenv (.venv), which `make venv` creates and which is
# re-installed only when pyproject.toml changes (stamp file .venv/.installed). A fresh clone needs
# nothing but python3 (>= 3.11) and access to PyPI: `make test` or `make demo` installs the rest.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HISTLOC := $(BIN)/histloc

.PHONY: help venv warmup demo test lint bench regress regress-ci schema clean distclean

help:  ## list the targets
	@grep -E '^[a-z][a-z0-9_-]*:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | expand -t 12

venv: $(STAMP)  ## create .venv, install histloc with its dev tools, compile its kernels (when pyproject.toml changed)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
		{ echo "error: histloc needs Python >= 3.11; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@echo "compiling histloc's numba kernels once (about a minute; later runs load them from the cache)"
	$(BIN)/python -m histloc_cli.warmup || echo "warning: the warm-up failed; kernels compile on first use" >&2
	touch $@

warmup: $(STAMP)  ## compile every numba kernel again (after an upgrade of numba, or with NUMBA_CACHE_DIR set)
	$(BIN)/python -m histloc_cli.warmup

demo: $(STAMP)  ## simulate, localize and report the paper's office scenario into demo/
	$(HISTLOC) run scenarios/paper_office.yaml -o demo --seed 7
	@echo "report: $(CURDIR)/demo/report/report.html"
	@echo "logs:   $(CURDIR)/demo/run.mcap, $(CURDIR)/demo/loc.mcap (open in Foxglove, see README)"

lint: $(STAMP)  ## ruff and mypy
	$(BIN)/ruff check .
	$(BIN)/mypy

test: lint  ## lint, then every test, on every core (pytest-xdist)
	$(BIN)/python -m pytest -q -n auto

bench: $(STAMP)  ## run every bench/bench_*.py; output also in bench/results.txt
	@tmp=$$(mktemp bench/.results.XXXXXX); trap 'rm -f "$$tmp"' EXIT; \
	for f in bench/bench_*.py; do \
		echo "== $$f"; \
		$(BIN)/python "$$f"; \
	done 2>&1 | tee "$$tmp"; \
	chmod 644 "$$tmp"; mv "$$tmp" bench/results.txt; \
	echo "wrote bench/results.txt"

regress: $(STAMP)  ## every scenario x 10 seeds, expectations checked (out/regress/)
	$(HISTLOC) regress --seeds 10

regress-ci: $(STAMP)  ## the small regression subset CI runs: smoke and one recorded case x 3 seeds, JUnit in out/ci/junit.xml
	$(HISTLOC) regress scenarios/smoke.yaml scenarios/intel_recorded_ci.yaml --seeds 3 --out out/ci --junit out/ci/junit.xml

schema: $(STAMP)  ## regenerate docs/scenario.schema.json and docs/scenarios.md from the scenario models
	$(HISTLOC) schema -o docs/scenario.schema.json
	$(HISTLOC) schema --markdown -o docs/scenarios.md

clean:  ## remove outputs and caches (keeps .venv and bench/results.txt)
	rm -rf demo out build .pytest_cache .mypy_cache .ruff_cache .histloc-cache
	find . -path ./$(VENV) -prune -o -type d -name __pycache__ -print0 | xargs -0 rm -rf

distclean: clean  ## also remove .venv
	rm -rf $(VENV)
