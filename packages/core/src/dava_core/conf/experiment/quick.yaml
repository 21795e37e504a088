# @package _global_
# `make table` on a 2-core CPU: all six models + the expert, one seed, target under 60 minutes.
# The epoch count is a time budget, not convergence (the paper trains 15000 epochs). Measured
# seconds per epoch (full 36-episode dataset, batch 5, 1 torch thread, two jobs side by side on
# the 2-core box): fcn_attention 14.3, active_single ~9, vanilla_fcn 7.2, active_layered 6.8,
# passive_single ~5, passive_layered ~4.9 -> the table1 sweep's two joblib workers finish one
# epoch of all six in ~26 s of wall time (~31 s when the box is busy). 100 epochs ~ 45-52 min of
# training, plus ~1 min per model of startup and rollouts (90 trials, 3 videos), the expert
# (~45 s) and the collection (~40 s): ~50-58 min for `make table`.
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
