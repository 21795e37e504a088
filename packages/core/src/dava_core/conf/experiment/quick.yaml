# @package _global_
# `make table` on a 2-core CPU: all six models + the expert, one seed, in about 61 minutes.
# The recipe (docs/notebook/recipe-search.md, "Training recipe"; every lever measured there): command labels,
# the quick dataset (`make collect`: 24 demonstrations per motion, 3 cm position jitter), the
# picking episodes taken three times per epoch, Adam lr 3e-3 annealed by a cosine to 3e-5, gradient
# clipping at 1, fp32 on every CPU (trainer.precision=32-true: in bf16 autocast, which `auto`
# chose on CPUs with native bf16, the recipe's three seeds scored 7/17/2 of 90 on the selection
# layouts against fp32's 28/37/12, for at most a quarter more speed; docs/models.md), batches of equal-length episodes, image
# augmentation, input-joint noise 0.01, joint dropout 0.7 (a sequence's input joints held at its
# first frame: the motion must be read from the image), image hold 0.5 over 1..10 steps (a
# sequence's input images held at its first frame: the start must be chosen from it; not for
# FCN Attention, recipe/quick/fcn_attention.yaml), the model's input frames centred on the
# mean training frame x 4 (data.frame_gain; on raw frames no model reads where the bottle is:
# the task-frame check, docs/notebook/recipe-search.md), tail hold 12 (every training sequence continued 12
# steps at its final rest: the closed loop runs past the demonstration's end), and for the
# attention family the
# queries at a fixed norm, tanh feature values and no bi-directional attention terms
# (recipe/shared/attention_family.yaml). The closed-loop success curve every 50 epochs (10
# trials per motion at validation layouts), the attention probe every 10. 100 epochs are a time
# budget, not convergence (the paper: 15000).
preset: quick
data:
  name: quick   # data/quick.h5, written by `make collect` (and `make table`)
  batch_size: 5
  frame_gain: 4.0  # model input = (frame - mean training frame) x 4 (dava_core.models.frame)
  motion_repeat:
    picking: 3  # picking's start is the minority choice (dragging and consecutive fetch the tool)
  augment:
    brightness: 0.05
    contrast: 0.1
    image_noise: 0.01
    joint_noise: 0.01
    joint_dropout: 0.7
    image_hold: 0.5
    image_hold_steps: 10
    tail_hold_steps: 12
trainer:
  max_epochs: 100
  lr: 0.003
  lr_schedule: cosine
  lr_min_ratio: 0.01
  gradient_clip_val: 1.0
  precision: 32-true  # the recipe's numbers on every CPU (auto: bf16 where native, a worse fit)
  accelerator: cpu
  val_every_n_epochs: 10
  checkpoint_every_n_epochs: 10
eval:
  trials_per_motion: 30
  record_videos: 1
  curve_every_n_epochs: 50
  curve_trials_per_motion: 10
  attention_probe_every_n_epochs: 10
