# @package _global_
# CI: all six models end to end, collection to report, in under 5 minutes on 2 CPU cores.
# The dataset is the tiny one of
#   dava-collect --out ${paths.data_dir}/smoke.h5 --limit 1 --val-per-motion 1 --image-size 32
# (one training and one validation episode per motion, 32x32 images). Numbers from this preset
# test the plumbing, not the models.
preset: smoke
data:
  name: smoke
  image_height: 32
  image_width: 32
  batch_size: 4
trainer:
  max_epochs: 2
  accelerator: cpu
  val_every_n_epochs: 1
  checkpoint_every_n_epochs: 1
  progress_bar: false
eval:
  trials_per_motion: 2
  batch_size: 2
  record_videos: 0
  curve_every_n_epochs: 1     # exercise the success curve: 1 trial per motion per epoch
  curve_trials_per_motion: 1
  attention_probe_every_n_epochs: 1
