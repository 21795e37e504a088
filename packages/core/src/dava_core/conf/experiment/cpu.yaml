# @package _global_
# The longest CPU recipe worth running: the quick preset's recipe for 1000 epochs (a few hours
# on 2 cores for the six models; resumable: re-run the same command after an interruption and
# killed cells continue from their last checkpoint). The success curve every 100 epochs.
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
