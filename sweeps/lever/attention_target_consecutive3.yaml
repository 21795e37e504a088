# @package _global_
# Lever: the attention target of attention_target_32 with the consecutive episodes taken three
# times per epoch, as picking is (epochs then cost about 1.7x). Why: the pick after a drag fails
# through both the scene the drag leaves and the state it leaves. `dava-pick-after-drag` on the
# three table1-quick32_target Active+Layered fits (selection layouts, 2026-12-24,
# reports/pick-after-drag/): in the scenes the drags left, the pick in the loop succeeds 18 of
# 49, a fresh pick (reset state) 23 of 49, and ordinary picking layouts 36 of 49 (seed 2 alone:
# 8, 14 and 9 of 15: there the state). Only the second halves of the 24 consecutive episodes
# show the pick after a drag (the tool lying beside the bottle, the state after 60 steps of
# dragging), against 72 picking episodes per epoch with the tool in its rack.
defaults:
  - /recipe/shared/attention_target@_here_
data:
  motion_repeat:
    consecutive: 3
tracking:
  lever: attention_target_consecutive3
