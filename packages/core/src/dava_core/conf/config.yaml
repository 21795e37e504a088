# dava-train's primary config. Every key is typed by dava_core.experiments.config.DavaConfig (dava_schema).
#   dava-train                                   # quick preset, Active+Layered, seed 0
#   dava-train experiment=paper model=vanilla_fcn seed=2
#   dava-train --multirun --config-dir sweeps --config-name table1     # Table I sweep
defaults:
  - dava_schema
  - data: tooluse
  # the model's typed keys at its defaults (experiments/config.py, model_schema), then its yaml
  - model_schema@model: ${model}
  - model: active_layered
  - trainer: default
  - eval: default
  - tracking: default
  - paths: default
  - _self_
  - experiment: quick
  # per-model settings of a preset (recipe/<preset>/<model>.yaml: model.* and, where one model
  # needs it, data.*), if any; after the preset, so they override it
  - optional recipe@_global_: ${experiment}/${model}

seed: 0
preset: ???          # set by the experiment preset (smoke | quick | quick32 | cpu | paper)
sweep_name: null     # tag of the MLflow run; sweeps/*.yaml set it
torch_threads: null  # null: torch's default; sweeps divide the CPUs among parallel jobs

hydra:
  run:
    dir: ${paths.root}/outputs/${preset}/${model.name}-s${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.root}/multirun/${hydra.job.config_name}/${preset}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${model.name}-s${seed}   # unique per job, whatever the sweep varies
  job:
    chdir: false
  # Hydra would write .hydra/ and open train_app.log in the run's folder before dava-train
  # could claim it (experiments/output_dir.py); dava-train writes both once the folder is its own.
  output_subdir: null
  job_logging:
    handlers:
      file:
        delay: true   # never opened by Hydra: the root logger gets dava-train's own file handler
    root:
      handlers: [console]
  callbacks:
    # Checks the MLflow store and creates the experiment once, in the launching process,
    # before parallel jobs race to create the sqlite tables.
    init_tracking:
      _target_: dava_core.experiments.tracking.InitTrackingCallback
