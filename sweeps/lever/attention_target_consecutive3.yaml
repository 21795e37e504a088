# @package _global_
# Lever: the attention target of attention_target_32 with the consecutive episodes taken three
# times per epoch, as picking is (epochs then cost about 1.7x). Why: the pick after a drag fails
# in the scene the drag leaves, not through the state the drag leaves: restarted from a fresh
# state in that scene (bottle and tool where the drag put them), the quick32_target fits pick
# 12 of 22 (seed 0, epoch 59) and 1 of 14 (seed 1) against 10 of 14 on ordinary picking layouts,
# and the bottle's head is 1.33 px off there against 0.47 px (32x32 frames; 2026-12-24,
# logs of that session). Only the second halves of the 24 consecutive episodes show the tool
# lying beside the bottle, against 72 picking episodes per epoch with the tool in its rack.
defaults:
  - /recipe/shared/attention_target@_here_
data:
  motion_repeat:
    consecutive: 3
tracking:
  lever: attention_target_consecutive3
