# @package _global_
# Lever: the two levers that lifted the consecutive motion on the attention target, together:
# 200 epochs (attention_target_e200: consecutive 41 of 90 against 18) and each consecutive
# episode's pick half twice more per epoch as its own episode (attention_target_pick_halves: 33
# of 90). Selection layouts, three seeds, 2026-12-24 (reports/levers-quick-levers-vs-
# attention_target_32/). About 2.7x the time of a 100-epoch attention-target fit.
defaults:
  - /recipe/shared/attention_target@_here_
data:
  pick_after_drag_copies: 2
trainer:
  max_epochs: 200
tracking:
  lever: attention_target_e200_pick_halves
