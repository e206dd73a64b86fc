# Two commands for a fresh machine with Python 3.11+: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "fusion_slam needs Python 3.11 or newer")'
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@$(PY) -c 'import open3d' 2>/dev/null || sh scripts/install_system_libs.sh
	@$(PY) -c 'import open3d' 2>/dev/null || { echo "open3d cannot load: run 'sudo apt-get install -y libusb-1.0-0' and retry"; exit 1; }
	@touch $(STAMP)

demo: setup
	$(VENV)/bin/fusion-slam demo --out results --overwrite

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: setup lint
	NUMBA_CACHE_DIR=$(CURDIR)/.venv/numba_cache $(PY) -m pytest -q

bench: setup
	$(PY) -m pip install --quiet -e '.[bench]'

clean:
	rm -rf $(VENV) results .pytest_cache .ruff_cache
