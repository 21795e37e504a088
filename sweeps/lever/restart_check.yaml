# @package _global_
# Lever: restart an initialisation whose heads never find the bottle (docs/models.md,
# "Restarting an initialisation"). Tried for seed 1 of the quick32 recipe, which picks nothing
# (its picks close at step 14, at the tool's handle). Measured 2026-12-24: no quick32 seed is
# below the threshold (seed 1's bottle R^2 is 0.45 at epoch 10), and a fit that passes the check
# is the same fit (validation losses equal to images_32's to the digit), so on quick32 this
# lever changes no fit; stopped after 35 epochs.
trainer:
  restart_check_epoch: 10
tracking:
  lever: restart_check
