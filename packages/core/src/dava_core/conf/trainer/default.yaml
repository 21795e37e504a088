# Adam, lr 1e-3 (paper Section IV-B); epochs per preset.
max_epochs: 15000
lr: 0.001
optimizer: adam
gradient_clip_val: null
accelerator: auto
devices: 1
precision: 32-true
deterministic: true
val_every_n_epochs: 10
checkpoint_every_n_epochs: 50
log_every_n_epochs: 1
