# Hyperparameter search for Active+Layered on the quick preset (CPU budget; for the paper's
# 15000 epochs use experiment=paper on a GPU and a database server as storage).
#   dava-tune active_layered                                  # run / resume the study
#   dava-tune active_layered --storage postgresql://u@host/optuna   # on each of several machines
#   dava-tune active_layered --report-only                    # reports/al-quick/ from the storage
study: al-quick               # Optuna study; also the MLflow parent run tune-<study>, reports/<study>/
storage: null                 # null: sqlite:///<repo>/optuna/<study>.db (or --storage URL)
n_trials: 30                  # TOTAL finished (COMPLETE + PRUNED) trials of the study; failures don't count
direction: minimize
objective: val/loss_joint     # a logged metric after the last validation, or success/rate (a rollout)
prune_metric: null            # null: the objective (val/loss_joint when the objective is a rollout)
sampler: {name: TPESampler, seed: 0, n_startup_trials: 8}   # any optuna.samplers class + kwargs
pruner: {name: MedianPruner, n_startup_trials: 5, n_warmup_steps: 20}  # null: no pruning; steps = epochs
experiment: dava-tune         # MLflow experiment of the parent and trial runs
heartbeat_s: 60               # a killed process's trial counts as running for 2 x this
max_consecutive_failures: 3   # a process stops after this many failed trials in a row
# Hydra overrides every trial starts from (then the command line's, then the tuned values).
overrides:
  - experiment=quick
  - model=active_layered
  - trainer.max_epochs=60
  - trainer.val_every_n_epochs=5
  - eval.record_videos=0
# Search space: Hydra override key -> float/int (low, high, log, step) or categorical (choices).
params:
  trainer.lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  data.batch_size: {type: categorical, choices: [4, 5, 8]}
  model.heads: {type: int, low: 2, high: 8}
  model.q_dim: {type: int, low: 6, high: 16}
  model.modal_hidden: {type: int, low: 20, high: 60, step: 10}
  model.shared_hidden: {type: int, low: 10, high: 40, step: 10}
  model.fcn_hidden: {type: categorical, choices: [[16, 16], [30, 30], [32, 64]]}
  model.alpha_feat: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}
  model.alpha_coord: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
