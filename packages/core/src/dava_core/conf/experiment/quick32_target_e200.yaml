# @package _global_
# quick32_target trained 200 epochs instead of 100 (the cosine schedule stretched over them): the
# recipe of lever attention_target_e200 (sweeps/lever/attention_target_e200.yaml), for every
# model. Beyond the paper, like quick32_target; its own Table I, `table1-quick32_target_e200`.
# Twice quick32_target's time per fit.
#   make table TABLE_PRESET=quick32_target_e200 SEEDS=0,1,2 TABLE_OVERRIDES="hydra.launcher.n_jobs=3 torch_threads=1"
defaults:
  - quick32_target
  - _self_
preset: quick32_target_e200
trainer:
  max_epochs: 200
