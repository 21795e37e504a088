# @package _global_
# `make table` on a 2-core CPU: all six models + the expert, one seed, target under 60 minutes.
# The epoch count is a time budget, not convergence (the paper trains 15000 epochs). Measured
# CPU seconds per epoch (1 torch thread, the full 36-episode dataset, batch 5): active_layered
# 8.6, vanilla_fcn 8.1, fcn_attention 17.3, active_single 10.5, passive_layered 5.7,
# passive_single 5.9 -> 56 s for one epoch of all six; two parallel jobs (table1 sweep) pack
# that into ~31 s of wall time per epoch, so 100 epochs ~ 52 min of training, plus ~1 min of
# rollouts per model (90 trials) and the collection.
preset: quick
data:
  name: tooluse
  batch_size: 5
trainer:
  max_epochs: 100
  accelerator: cpu
  val_every_n_epochs: 10
  checkpoint_every_n_epochs: 10
eval:
  trials_per_motion: 30
  record_videos: 1
