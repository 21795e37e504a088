# Table I: the six models x seeds, plus the scripted expert and the blind mean plan (evaluation
# only, the same trials), as
# one Hydra multirun, jobs in parallel through joblib.
#   dava-train --multirun --config-dir sweeps --config-name table1                 # quick, 3 seeds
#   dava-train --multirun --config-dir sweeps --config-name table1 seed=0          # make table
#   dava-train --multirun --config-dir sweeps --config-name table1 experiment=paper \
#       seed=0,1,2,3,4 hydra.launcher.n_jobs=3
# Running the same command again skips cells that already have a FINISHED run and resumes
# killed ones. Torch threads per job = CPUs // n_jobs.
defaults:
  - config
  - override hydra/launcher: joblib
  - _self_

sweep_name: table1
trainer:
  progress_bar: false   # parallel jobs share one terminal
torch_threads: ${dava_threads_per_job:${hydra:launcher.n_jobs}}
tracking:
  experiment: table1-${preset}

hydra:
  searchpath:
    - pkg://dava_core.conf
  launcher:
    n_jobs: 2
  sweeper:
    params:
      model: ${dava_sweep_models:}  # the registered Table I models, then expert,mean_plan
      seed: 0,1,2
