# @package _global_
# `make table` on a 2-core CPU: all six models, one seed, target under 60 minutes.
# The epoch count is a budget (about 8 minutes of training per model), not convergence.
preset: quick
data:
  name: tooluse
  batch_size: 5
trainer:
  max_epochs: 300
  accelerator: cpu
  val_every_n_epochs: 10
  checkpoint_every_n_epochs: 25
eval:
  trials_per_motion: 30
  record_videos: 1
