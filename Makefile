# magcarrier: two commands on a fresh machine, `make figures` and `make test`.
# Each creates what it needs (.venv, Jupyter kernel, firmware toolchain) first.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
KERNEL ?= magcarrier
FIGURES ?= figures
STAMP  := $(VENV)/.magcarrier-installed
DOCS_STAMP := $(VENV)/.magcarrier-docs-installed
SHELL  := /bin/bash
.SHELLFLAGS := -o pipefail -ec
# pip on this workplace prints a warning per package about absent local indexes; keep errors only
PIPQUIET := 2>&1 | { grep -v -e 'is ignored: it is neither' -e '^  ' -e '^$$' || true; }
# Python caches compiled modules (and pytest its rewritten test modules) in __pycache__: a
# machine that turns this off (PYTHONDONTWRITEBYTECODE=1) recompiles every module in every
# process, which costs make test about a minute on 2 cores; the caches are git-ignored
unexport PYTHONDONTWRITEBYTECODE
APT_PACKAGES := gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config make gcc chromium

.PHONY: all venv figures docs test check lint pytest notebooks-quick lab bench tune firmware harness apt-deps clean

all: figures

# packages go in with uv, given pip's configuration (tools/venv_install.py): about 17 s on
# 2 cores where pip took about 70 s; pip installs them when uv cannot
INSTALL := $(PY) tools/venv_install.py $(PY)

$(STAMP): pyproject.toml tools/venv_install.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(INSTALL) -e '.[test,bench]' $(PIPQUIET)
	$(PY) -m ipykernel install --sys-prefix --name $(KERNEL) --display-name "Python (magcarrier)" >/dev/null
	touch $@

venv: $(STAMP)

# Debian packages for the firmware toolchain, the AVR simulator and the live view's browser
# test (chromium, driven by playwright without a browser download), installed when missing.
apt-deps:
	@if command -v avr-gcc >/dev/null && command -v simavr >/dev/null && command -v chromium >/dev/null && test -f /usr/include/simavr/sim_avr.h -o -f /usr/include/simavr/simavr/sim_avr.h; then :; \
	elif [ "$$(id -u)" = 0 ]; then \
	  echo "installing Debian packages: $(APT_PACKAGES)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(APT_PACKAGES)) >/dev/null; \
	elif command -v sudo >/dev/null; then \
	  sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(APT_PACKAGES); \
	else echo "need root or sudo to install: $(APT_PACKAGES)"; exit 1; fi

firmware: apt-deps
	$(MAKE) -C rig/firmware

harness: apt-deps
	$(MAKE) -C rig/simavr

# two notebooks at once (2 cores: about 2 min instead of 3). The times a notebook reports
# (planning, detection) are then taken beside another notebook; `make figures FIGURE_JOBS=1`
# runs one at a time, and `make bench` is the record of speed.
FIGURE_JOBS ?= 2

figures: $(STAMP)
	$(PY) -m magcarrier.cli.figures --kernel $(KERNEL) --jobs $(FIGURE_JOBS) --out $(FIGURES)

# the documentation site, from what `make figures` produced (build/notebooks, figures/claims.csv;
# the build says "run make figures first" without them); warnings are errors. The docs extra
# is installed here and for `make test` (its browser test builds the site), not for `make figures`.
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(INSTALL) -e '.[docs]' $(PIPQUIET)
	touch $@

# build/docs/complete marks a build without a warning. An incremental build re-reads only
# what changed and does not repeat the warnings of the pages it keeps: after a failed build
# everything is read again. tests/test_docs_site.py starts from a complete build's doctrees.
docs: $(DOCS_STAMP)
	test -f build/docs/complete || rm -rf build/docs/doctrees
	rm -f build/docs/complete
	$(VENV)/bin/sphinx-build -j 2 -W --keep-going -q -b html -d build/docs/doctrees docs build/docs/html
	touch build/docs/complete
	@echo "[magcarrier] site: build/docs/html/index.html"

lint: $(STAMP)
	$(VENV)/bin/ruff check magcarrier tests tools
	$(VENV)/bin/ruff format --check magcarrier tests tools

# the quick tier (about a minute on 2 cores): ruff, then every test not marked slow or e2e,
# in two processes (pytest-xdist; a test file stays on one, so module fixtures run once)
check: lint
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not slow and not e2e"

# tests/ (incl. the walls test, the wheel test, the browser tests of the live view, the site
# and a notebook in JupyterLab, and every notebook run in quick mode: tests/test_notebooks.py)
# and the docstrings' Examples, in two processes
pytest: $(DOCS_STAMP) firmware harness
	$(PY) -m pytest -q -n 2 --dist loadfile --doctest-modules tests magcarrier

# every notebook with small parameters, two at once, into build/test-figures (make test runs
# them inside pytest, beside the other tests, and checks what each executed copy shows)
notebooks-quick: $(STAMP)
	$(PY) -m magcarrier.cli.figures --kernel $(KERNEL) --quick --jobs 2 --out build/test-figures

test: lint pytest

# Jupyter refuses to start as root unless told; pass --allow-root only when the user is root.
LAB_ROOT_FLAG := $(if $(filter 0,$(shell id -u)),--allow-root,)

lab: $(STAMP)
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks $(LAB_ROOT_FLAG)

bench: $(STAMP) firmware harness
	$(PY) -m tests.bench --out $(FIGURES)/bench

tune: $(STAMP)
	$(PY) -m magcarrier.cli.tune --out data/gains

clean:
	rm -rf build .pytest_cache .ruff_cache docs/generated docs/notebooks docs/api/generated
	-$(MAKE) -C rig/firmware clean
	-$(MAKE) -C rig/simavr clean
