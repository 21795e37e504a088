# @package _global_
# Lever: restart an initialisation whose heads never find the bottle (docs/models.md,
# "Restarting an initialisation"). Seed 1 of the quick32 recipe picks nothing (0/30 on the
# selection and the test layouts): its picks close at step 14, 27 cm from the bottle, at the
# tool's handle, i.e. it drags where it should pick, as if it did not see the bottle.
trainer:
  restart_check_epoch: 10
tracking:
  lever: restart_check
