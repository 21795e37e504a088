# @package _global_
# CI: all six models end to end, collection to report, in under 5 minutes on 2 CPU cores.
preset: smoke
data:
  name: smoke
  batch_size: 4
trainer:
  max_epochs: 2
  accelerator: cpu
  val_every_n_epochs: 1
  checkpoint_every_n_epochs: 1
eval:
  trials_per_motion: 2
  record_videos: 0
