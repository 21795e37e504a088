# @package _global_
# Lever: the attention target of attention_target_32 plus head 2 pulled onto the gripper tip.
# Why: on quick32 with the target, the failed picks (picking, and the pick after a drag) close
# 2-8 cm off the bottle, often still high above it (reports/pick-after-drag/, 2026-12-24). The
# recipe holds the input joints of 70% of the training sequences at their first frame (joint
# dropout), so the arm's place must often be read from the image; a head on the gripper gives
# the model the gripper-to-bottle offset the pick must close.
defaults:
  - /recipe/shared/attention_target@_here_
model:
  target_heads: [object, tool_handle, gripper_tip]
tracking:
  lever: attention_target_gripper
