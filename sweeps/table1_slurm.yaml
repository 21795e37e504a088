# Table I on a SLURM cluster: the same cells as table1.yaml, one array job per cell, one GPU
# each, through hydra-submitit-launcher (`pip install -e 'packages/core[slurm]'`).
#   dava-train --multirun --config-dir sweeps --config-name table1_slurm experiment=paper \
#       hydra.launcher.partition=gpu hydra.launcher.account=mylab
# Point tracking.uri (or MLFLOW_TRACKING_URI) at an MLflow server or a database that every node
# can reach; a sqlite file on NFS is not safe under concurrent writers. Re-submit the same
# command to fill in unfinished cells.
defaults:
  - config
  - override hydra/launcher: submitit_slurm
  - _self_

sweep_name: table1
trainer:
  progress_bar: false
torch_threads: ${hydra:launcher.cpus_per_task}
tracking:
  experiment: table1-${preset}

hydra:
  searchpath:
    - pkg://dava_core.conf
  launcher:
    # hydra-submitit-launcher's, with a failed cell's job FAILED in SLURM too
    _target_: hydra_plugins.dava_slurm_launcher.SlurmLauncher
    timeout_min: 1440
    nodes: 1
    tasks_per_node: 1
    gpus_per_node: 1
    cpus_per_task: 8
    mem_gb: 32
    partition: null
    account: null
    array_parallelism: 18
    max_num_timeout: 3     # requeue on time-out; the job resumes its MLflow run and checkpoint
  sweeper:
    params:
      model: ${dava_sweep_models:}  # the registered Table I models, then expert,mean_plan
      seed: 0,1,2
