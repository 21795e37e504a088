# @package _global_
# quick32_target trained 400 epochs instead of 100 (the cosine schedule stretched over them): the
# recipe of lever attention_target_e400 (sweeps/lever/attention_target_e400.yaml), for every
# model. Beyond the paper, like quick32_target; its own Table I, `table1-quick32_target_e400`.
# Four times quick32_target's time per fit (about an hour per fit with three jobs on 2 cores).
#   make table TABLE_PRESET=quick32_target_e400 SEEDS=0,1,2 TABLE_OVERRIDES="hydra.launcher.n_jobs=3 torch_threads=1"
defaults:
  - quick32_target
  - _self_
preset: quick32_target_e400
trainer:
  max_epochs: 400
