# @package _global_
# `make table` on a 2-core CPU: all six models + the expert, one seed, in about an hour.
# The recipe (docs/models.md, "Training recipe"; every lever measured there): command labels,
# Adam lr 3e-3 annealed by a cosine to 3e-5, gradient clipping at 1, bf16 autocast (this CPU has
# AMX-bf16), batches of equal-length episodes, image/joint augmentation, joint dropout 0.3 (a
# sequence's input joints held at its first frame: the motion must be read from the image), and
# for the attention family no bi-directional attention terms (recipe/shared/attention_family.yaml: at
# 3e-3 they make every head one-hot on a fixed cell within 20 epochs). Measured on
# Active+Layered alone, 150 epochs: picking 0/30, dragging 7/30, consecutive 1/30 on the Table I
# layouts (the previous recipe, lr 1.5e-3 with the attention terms, 250 epochs: 0/1/0). The
# closed-loop success curve every 50 epochs (10 trials per motion at validation layouts), the
# attention probe every 10. 150 epochs are a time budget, not convergence (the paper: 15000).
preset: quick
data:
  name: tooluse
  batch_size: 5
  augment:
    brightness: 0.05
    contrast: 0.1
    image_noise: 0.01
    joint_noise: 0.03
    joint_dropout: 0.3
trainer:
  max_epochs: 150
  lr: 0.003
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
