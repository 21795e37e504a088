# @package _global_
# Lever: the attention target of attention_target_32 plus head 2 pulled onto the gripper tip.
# Why: on quick32 with the target, the failed picks (picking, and the pick after a drag) close
# 2-8 cm off the bottle, often still high above it, and a fresh-state pick in the scene a drag
# left is no better than the pick in the loop (12 of 22 both, seed 0 at epoch 59, 2026-12-24):
# the precision of the pick is the gap, not the state the drag leaves. The recipe holds the
# input joints of 70% of the training sequences at their first frame (joint dropout), so the
# arm's place must often be read from the image; a head on the gripper gives the model the
# gripper-to-bottle offset the pick must close.
defaults:
  - /recipe/shared/attention_target@_here_
model:
  target_heads: [object, tool_handle, gripper_tip]
tracking:
  lever: attention_target_gripper
