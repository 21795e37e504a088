# @package _global_
# The quick preset's recipe for 1000 epochs (9-10 hours on 2 cores for the six models;
# resumable: re-run the same command after an interruption and killed cells continue from their
# last checkpoint). The success curve every 100 epochs. Measured so far, longer training loses
# the pick (140 epochs: 0, 1 and 0 of 30 in three runs) and 128x128 frames do not help either
# (README, "presets"; docs/notebook/recipe-search.md): no recipe longer than quick has been found worth running.
#   dava-train --multirun --config-dir sweeps --config-name table1 experiment=cpu seed=0
defaults:
  - quick
  - _self_
preset: cpu
trainer:
  max_epochs: 1000
  checkpoint_every_n_epochs: 25
eval:
  curve_every_n_epochs: 100
