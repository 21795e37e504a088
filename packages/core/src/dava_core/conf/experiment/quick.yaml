# @package _global_
# `make table` on a 2-core CPU: all six models + the expert, one seed, in at most 90 minutes.
# The recipe (docs/models.md, "Training recipe"; every lever measured there): command labels,
# Adam lr 1.5e-3 annealed by a cosine to 1.5e-5 (3e-3 makes every attention head one-hot on
# a fixed cell within 20 epochs), gradient clipping at 1, bf16 autocast (this CPU has
# AMX-bf16), batches of equal-length episodes, image/joint augmentation, the closed-loop
# success curve every 50 epochs (10 trials per motion at validation layouts) and the attention
# probe every 10. 250 epochs are a time budget, not convergence (the paper trains 15000).
preset: quick
data:
  name: tooluse
  batch_size: 5
  augment:
    brightness: 0.05
    contrast: 0.1
    image_noise: 0.01
    joint_noise: 0.03
trainer:
  max_epochs: 250
  lr: 0.0015
  lr_schedule: cosine
  lr_min_ratio: 0.01
  gradient_clip_val: 1.0
  precision: bf16-mixed
  accelerator: cpu
  val_every_n_epochs: 10
  checkpoint_every_n_epochs: 10
eval:
  trials_per_motion: 30
  record_videos: 1
  curve_every_n_epochs: 50
  curve_trials_per_motion: 10
  attention_probe_every_n_epochs: 10
