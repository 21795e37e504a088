# Adam, lr 1e-3 (paper Section IV-B); epochs per preset.
max_epochs: 15000
lr: 0.001
lr_schedule: constant   # constant | cosine (annealed per epoch to lr * lr_min_ratio)
lr_min_ratio: 0.01
attention_lr_scale: 1.0  # x lr for what decides where the heads look (keys, queries; docs/notebook/recipe-search.md)
adam_beta2: 0.999       # Adam's second-moment decay (torch's default); 0.99 follows a growing gradient's scale faster
gradient_clip_val: null
tbptt_steps: 0          # > 0: truncated BPTT, batches cut into windows of this many steps (data/windows.py)
accelerator: auto
devices: 1
precision: 32-true      # bf16-mixed: autocast; auto: bf16 where native (AMX-bf16), else fp32
deterministic: true
val_every_n_epochs: 10
checkpoint_every_n_epochs: 50
# > 0: after this many epochs, restart a fit whose heads cannot tell where the bottle is
# (attention/object_r2 below the minimum), at most max_restarts times (training/restart.py)
restart_check_epoch: 0
restart_min_object_r2: 0.05
max_restarts: 2
