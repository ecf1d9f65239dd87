# Two entry points (see README): `make serve` and `make test`. Both set up .venv on first use;
# each installs only what its target needs (serving: the package alone).
VENV ?= .venv
PY := $(VENV)/bin/python
PACKAGE := $(VENV)/.installed-package
TOOLS := $(VENV)/.installed-tools

.PHONY: serve test lint bench setup

setup: $(TOOLS)

$(PY):
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(PACKAGE): pyproject.toml | $(PY)
	$(PY) -m pip install -q -e .
	touch $@

# the test tools and the cluster extra (the tests run the Dask engine)
$(TOOLS): pyproject.toml | $(PY)
	$(PY) -m pip install -q -e '.[test,cluster]'
	touch $@ $(PACKAGE)

serve: $(PACKAGE)
	$(VENV)/bin/handviz serve $(ARGS)

lint: $(TOOLS)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports

test: $(TOOLS) lint
	bash scripts/ensure-chromium.sh
	bash scripts/ensure-gltf-validator.sh
	$(PY) -m pytest $(PYTEST_ARGS)

bench: $(TOOLS)
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done
