# dava: the README's commands. Every target bootstraps .venv through `install`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

PACKAGES := packages/sim packages/core packages/baselines
INSTALL_INPUTS := constraints.txt pyproject.toml $(addsuffix /pyproject.toml,$(PACKAGES))

.PHONY: install table test collect lint bench ui clean

install: $(STAMP)

# Re-runs only when a pyproject or the constraints change: a second `make install` installs nothing.
$(STAMP): $(INSTALL_INPUTS)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt torch
	$(BIN)/python -m pip install --quiet -c constraints.txt \
	  -e packages/sim -e 'packages/core[slurm]' -e packages/baselines -e '.[dev]'
	@touch $(STAMP)
	@echo "dava: .venv ready"

DATA := data/tooluse.h5

table: install
	$(BIN)/dava-collect --out $(DATA) --skip-existing
	$(BIN)/dava-view $(DATA) --sheet reports/dataset/contact_sheet.png
	@echo "dava: dataset $(DATA); contact sheet reports/dataset/contact_sheet.png"

collect: install
	$(BIN)/dava-collect --out $(DATA)

test: install
	$(BIN)/python -m pytest

lint: install
	$(BIN)/ruff check packages tests benchmarks

bench: install
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# MLflow UI on the default backend (sqlite under the repo, or $DAVA_HOME); port: DAVA_UI_PORT.
ui: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; port="$${DAVA_UI_PORT:-5000}"; \
	mkdir -p "$$home/mlruns/artifacts"; \
	echo "dava: MLflow UI at http://127.0.0.1:$$port (backend sqlite:///$$home/mlruns/mlflow.db); Ctrl-C stops it"; \
	exec $(BIN)/mlflow ui --host 127.0.0.1 --port "$$port" \
	  --backend-store-uri "sqlite:///$$home/mlruns/mlflow.db" \
	  --artifacts-destination "$$home/mlruns/artifacts"

clean:
	rm -rf outputs multirun .pytest_cache
