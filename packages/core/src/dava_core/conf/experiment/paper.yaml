# @package _global_
# The paper's training settings (Section IV-B): 15000 epochs, batch 5, Adam lr 1e-3. For a GPU.
preset: paper
data:
  name: tooluse
  batch_size: 5
trainer:
  max_epochs: 15000
  lr: 0.001
  accelerator: auto
  val_every_n_epochs: 50
  checkpoint_every_n_epochs: 250
eval:
  trials_per_motion: 30
  record_videos: 2
