# dava: the README's commands. Every target bootstraps .venv through `install`.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
# pip warns about local package mirrors of this machine that do not exist; keep the log readable.
QUIET_PIP := 2> >(grep -v "is ignored: it is neither" >&2)
# make test's and make test-full's pytest-xdist workers (one per core of a 2-core machine; PYTEST_WORKERS= runs
# the suite in one process)
PYTEST_WORKERS ?= -n 2 --dist loadfile
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

PACKAGES := packages/sim packages/core packages/baselines
INSTALL_INPUTS := constraints.txt pyproject.toml $(addsuffix /pyproject.toml,$(PACKAGES))

.PHONY: help install table table-slurm table-slurm-local smoke analysis test test-full collect lint bench ui tune-ui clean

# Plain `make`: what each target does.
help:
	@echo "dava: make <target>"
	@echo "  table        Table I: collect, train the six models + expert + blind reference, report"
	@echo "               (TABLE_PRESET=smoke: about a minute; SEEDS=0,1,2 for a committed table;"
	@echo "               ENSEMBLE=3 with 3k seeds: also the table of disjoint ensembles of 3)"
	@echo "  table-slurm  Table I as SLURM jobs (MLFLOW_TRACKING_URI=<server>, SLURM_OVERRIDES=partition...)"
	@echo "  table-slurm-local  the same on a one-node cluster and MLflow server started here"
	@echo "  smoke        the whole chain on a tiny dataset in about a minute (numbers meaningless)"
	@echo "  analysis     Table II, the LSTM-state PCA and the generalisation tests of the last table"
	@echo "  test         the fast tier of the tests (a few minutes; skips those marked slow)"
	@echo "  test-full    every test (what CI runs; under 20 minutes on 2 cores)"
	@echo "  collect      the quick and quick32 datasets (data/quick.h5, data/quick32.h5)"
	@echo "  bench        every benchmark script under benchmarks/ (prints figures)"
	@echo "  ui, tune-ui  the MLflow UI, the Optuna dashboard"
	@echo "  lint         ruff over packages, tests and benchmarks"
	@echo "  install      .venv (every target bootstraps it)"

install: $(STAMP)

# Re-runs only when a pyproject or the constraints change: a second `make install` installs nothing.
$(STAMP): $(INSTALL_INPUTS)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip $(QUIET_PIP)
	$(BIN)/python -m pip install --quiet -c constraints.txt torch $(QUIET_PIP)
	$(BIN)/python -m pip install --quiet -c constraints.txt \
	  -e packages/sim -e 'packages/core[slurm]' -e packages/baselines -e '.[dev]' $(QUIET_PIP)
	@touch $(STAMP)
	@echo "dava: .venv ready"

DATA := data/tooluse.h5
# The quick and cpu presets' dataset (data.name=quick, docs/models.md "The current recipe"): two
# demonstrations per training layout (24 per motion), positions jittered by up to 3 cm. Seed 1:
# seed 0's draw puts one distant bottle 1 cm beyond the distant range, where the drag fails.
QUICK_COLLECT = --jitter 0.03 --demos-per-layout 2 --seed 1

# Table I: collect (kept when up to date), the sweep (six models + the expert and the blind
# reference, one seed, preset quick32 since 2026-12-24: the committed table's; cells
# with a FINISHED run are skipped, killed ones resumed: re-run `make table` after an
# interruption), then the report, which is written even when a job failed (failed runs are
# listed as excluded); the sweep's exit status is kept. `make table TABLE_PRESET=smoke`: the
# whole chain on a tiny dataset in about a minute (numbers meaningless).
# `make table TABLE_OVERRIDES=tracking.skip_finished=false` retrains every cell at the current
# commit (the report then uses the newest FINISHED run per cell: a table of one commit).
TABLE_PRESET ?= quick32
TABLE_OVERRIDES ?=
# `make table SEEDS=0,1,2`: the three seeds a committed table needs (quick32: about 2.6 hours
# on 2 cores with TABLE_OVERRIDES="hydra.launcher.n_jobs=3 torch_threads=1", 2026-12-24;
# quick: 7-9 hours)
SEEDS ?= 0
# `make table SEEDS=0,1,2,3,4,5 ENSEMBLE=3`: after the table, every model's fits as disjoint
# ensembles of 3 (dava-ensembles; each ensemble a seed of reports/table1-<preset>-ensemble3/)
ENSEMBLE ?=
TABLE_EXPERIMENT = table1-$(TABLE_PRESET)
COLLECT_smoke = --out "$$home/data/smoke.h5" --limit 1 --val-per-motion 1 --image-size 32
COLLECT_quick = --out "$$home/data/quick.h5" $(QUICK_COLLECT)
COLLECT_cpu = $(COLLECT_quick)
COLLECT_quick32 = --out "$$home/data/quick32.h5" $(QUICK_COLLECT) --image-size 32
COLLECT_quick32_target = $(COLLECT_quick32)
COLLECT_quick32_target_e200 = $(COLLECT_quick32)
COLLECT_quick32_target_e400 = $(COLLECT_quick32)
DATA_smoke = data/smoke.h5
DATA_quick = data/quick.h5
DATA_cpu = data/quick.h5
DATA_quick32 = data/quick32.h5
DATA_quick32_target = $(DATA_quick32)
DATA_quick32_target_e200 = $(DATA_quick32)
DATA_quick32_target_e400 = $(DATA_quick32)
TABLE_COLLECT = $(or $(COLLECT_$(TABLE_PRESET)),--out "$$home/$(DATA)")
TABLE_DATASET = $(or $(DATA_$(TABLE_PRESET)),$(DATA))
TABLE_DATA = "$$home/$(TABLE_DATASET)"
# named after the dataset, not the preset: presets that share a dataset share its sheet
TABLE_SHEET = "$$home/reports/dataset/contact_sheet_$(basename $(notdir $(TABLE_DATASET))).png"

# The contact sheet and the report are drawn after the sweep: written before it, a regenerated
# (tracked) figure would make every run's provenance read "dirty".
table: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; \
	$(BIN)/dava-collect $(TABLE_COLLECT) --skip-existing --quiet || exit $$?; \
	$(BIN)/dava-train --multirun --config-dir sweeps --config-name table1 \
	  experiment=$(TABLE_PRESET) seed=$(SEEDS) $(TABLE_OVERRIDES); status=$$?; \
	$(BIN)/dava-view $(TABLE_DATA) --sheet $(TABLE_SHEET) || exit $$?; \
	$(BIN)/dava-report --experiment $(TABLE_EXPERIMENT) || exit $$?; \
	echo "dava: Table I at $$home/reports/$(TABLE_EXPERIMENT)/success_rates.md (.csv, .tex, learning_curves.png)"; \
	if [ -n "$(ENSEMBLE)" ]; then \
	  $(BIN)/dava-ensembles --experiment $(TABLE_EXPERIMENT) --size $(ENSEMBLE) \
	    --out "$$home/eval/ensembles/$(TABLE_EXPERIMENT)" || exit $$?; \
	  $(BIN)/dava-report --experiment $(TABLE_EXPERIMENT)-ensemble$(ENSEMBLE) || exit $$?; \
	  echo "dava: Table I of ensembles of $(ENSEMBLE) at $$home/reports/$(TABLE_EXPERIMENT)-ensemble$(ENSEMBLE)/success_rates.md"; \
	fi; \
	echo "dava: compare the runs in the MLflow UI: make ui  (then open http://127.0.0.1:$${DAVA_UI_PORT:-5000}, experiment $(TABLE_EXPERIMENT))"; \
	exit $$status

# Table I as SLURM jobs through submitit (sweeps/table1_slurm.yaml), every job tracked in one MLflow
# server that all nodes reach:
#   make table-slurm MLFLOW_TRACKING_URI=http://<host>:5000 \
#       SLURM_OVERRIDES="hydra.launcher.partition=gpu hydra.launcher.account=mylab" SEEDS=0,1,2
SLURM_OVERRIDES ?=
# CPU jobs of one core on scripts/slurm-local's node (partition local, no GPU)
SLURM_LOCAL = hydra.launcher.gpus_per_node=null hydra.launcher.cpus_per_task=1 \
  hydra.launcher.mem_gb=2 hydra.launcher.partition=local hydra.launcher.array_parallelism=2
table-slurm: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; \
	case "$${MLFLOW_TRACKING_URI:-}" in http://*|https://*) ;; *) \
	  echo "dava: table-slurm needs MLFLOW_TRACKING_URI=http://<host>:<port>, an MLflow server every node reaches (a sqlite file on NFS is unsafe); make table-slurm-local starts one here" >&2; exit 2;; esac; \
	$(BIN)/dava-collect $(TABLE_COLLECT) --skip-existing --quiet || exit $$?; \
	$(BIN)/dava-train --multirun --config-dir sweeps --config-name table1_slurm \
	  experiment=$(TABLE_PRESET) seed=$(SEEDS) $(SLURM_OVERRIDES) $(TABLE_OVERRIDES); status=$$?; \
	$(BIN)/dava-report --experiment $(TABLE_EXPERIMENT) || exit $$?; \
	echo "dava: Table I at $$home/reports/$(TABLE_EXPERIMENT)/success_rates.md (runs on $$MLFLOW_TRACKING_URI)"; \
	exit $$status

# The same on this machine: scripts/slurm-local's one-node cluster and an MLflow server on loopback
# (port DAVA_SLURM_MLFLOW_PORT, default 5055, store mlruns/mlflow.db as `make ui` shows it), both
# stopped afterwards. TABLE_PRESET=smoke: about 2.5 minutes on 2 cores.
table-slurm-local: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; port="$${DAVA_SLURM_MLFLOW_PORT:-5055}"; \
	scripts/slurm-local install && scripts/slurm-local up || exit $$?; \
	eval "$$(scripts/slurm-local env)"; mkdir -p "$$home/mlruns/artifacts"; \
	$(BIN)/mlflow server --host 127.0.0.1 --port "$$port" --workers 1 \
	  --backend-store-uri "sqlite:///$$home/mlruns/mlflow.db" \
	  --artifacts-destination "$$home/mlruns/artifacts" > "$$home/mlruns/slurm-server.log" 2>&1 & \
	server=$$!; trap 'kill $$server 2>/dev/null; scripts/slurm-local down' EXIT; \
	for i in $$(seq 120); do curl -sf "http://127.0.0.1:$$port/health" >/dev/null && break; sleep 0.5; done; \
	$(MAKE) --no-print-directory table-slurm MLFLOW_TRACKING_URI="http://127.0.0.1:$$port" \
	  SLURM_OVERRIDES="$(SLURM_LOCAL) $(SLURM_OVERRIDES)"

# The one-minute chain (collect -> train -> rollouts -> report) on a tiny dataset: the check that
# everything runs, not a result.
smoke:
	@$(MAKE) --no-print-directory table TABLE_PRESET=smoke

# Table II (which head follows which target), the LSTM-state PCA (Fig. 9) and the generalisation
# tests (untrained tools, distractors, relocation) for the models of the last `make table`.
# dava-generalise runs first: its MLflow runs record the commit and whether the tree is dirty, and
# the other two write tracked report files.
analysis: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; \
	$(BIN)/dava-generalise --experiment $(TABLE_EXPERIMENT) --trials 10 --quiet || exit $$?; \
	$(BIN)/dava-roles --experiment $(TABLE_EXPERIMENT) --data $(TABLE_DATA) --trials 10 || exit $$?; \
	run=$$($(BIN)/python -c "from dava_core.experiments.pca_cli import newest_run; print(newest_run('$(TABLE_EXPERIMENT)'))") || exit $$?; \
	$(BIN)/dava-pca --run-id $$run --out "$$home/reports/$(TABLE_EXPERIMENT)/lstm_pca.png"

# The presets' datasets (quick and cpu: data/quick.h5; quick32: the same demonstrations at 32x32);
# `dava-collect --out data/tooluse.h5` is the paper's 12 demonstrations per motion (experiment=paper).
collect: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; \
	$(BIN)/dava-collect $(COLLECT_quick) || exit $$?; \
	$(BIN)/dava-collect $(COLLECT_quick32)

# The fast tier: everything but the tests marked slow (training runs, sweeps, studies, the
# full expert protocol). test-full is the whole suite. Both in two worker processes, and both
# end with the slowest tests (the suite must stay under 20 minutes on 2 cores: see which).
PYTEST_DURATIONS ?= --durations=15
test: install
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_WORKERS) $(PYTEST_DURATIONS)

test-full: install
	$(BIN)/python -m pytest $(PYTEST_WORKERS) $(PYTEST_DURATIONS)

lint: install
	$(BIN)/ruff check packages tests benchmarks

# The benchmarks time epochs on the quick and quick32 datasets: collected first if missing
# (about 40 s each).
bench: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; \
	$(BIN)/dava-collect $(COLLECT_quick) --skip-existing --quiet || exit $$?; \
	$(BIN)/dava-collect $(COLLECT_quick32) --skip-existing --quiet || exit $$?; \
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# MLflow UI on the default backend (sqlite under the repo, or $DAVA_HOME); port: DAVA_UI_PORT.
# optuna-dashboard on a study's storage (history, importances, parallel coordinates), loopback
# only. STUDY=<name>: optuna/<name>.db; default: the newest study database; port DAVA_TUNE_UI_PORT.
tune-ui: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; port="$${DAVA_TUNE_UI_PORT:-8080}"; \
	db="$(if $(STUDY),$$home/optuna/$(STUDY).db,$$(ls -t "$$home"/optuna/*.db 2>/dev/null | head -1))"; \
	if [ -z "$$db" ] || [ ! -f "$$db" ]; then \
	  echo "dava: no study database $${db:-under $$home/optuna/}; run dava-tune first (e.g. dava-tune smoke), or give STUDY=<name>" >&2; exit 2; fi; \
	echo "dava: Optuna dashboard at http://127.0.0.1:$$port (storage sqlite:///$$db); Ctrl-C stops it"; \
	exec $(BIN)/optuna-dashboard --host 127.0.0.1 --port "$$port" "sqlite:///$$db"

ui: install
	@home="$${DAVA_HOME:-$(CURDIR)}"; port="$${DAVA_UI_PORT:-5000}"; \
	mkdir -p "$$home/mlruns/artifacts"; \
	echo "dava: MLflow UI at http://127.0.0.1:$$port (backend sqlite:///$$home/mlruns/mlflow.db); Ctrl-C stops it"; \
	exec $(BIN)/mlflow ui --host 127.0.0.1 --port "$$port" \
	  --backend-store-uri "sqlite:///$$home/mlruns/mlflow.db" \
	  --artifacts-destination "$$home/mlruns/artifacts"

clean:
	rm -rf outputs multirun .pytest_cache
