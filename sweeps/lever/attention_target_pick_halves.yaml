# @package _global_
# Lever: the attention target of attention_target_32 with the pick half of every consecutive
# training episode also taken twice per epoch as an episode of its own, started afresh at the
# neutral frame after the drag (data.pick_after_drag_copies; an epoch then holds 48 more
# sequences of 60 steps, about a third more time). Why: in the scenes the drags left, a fresh
# pick (reset state) of the three table1-quick32_target Active+Layered fits succeeds 23 of 49
# against 36 of 49 on ordinary picking layouts (reports/pick-after-drag/, 2026-12-24): the scene
# itself, the bottle beside the tool lying where a drag leaves it, is picked badly, and only
# these halves show it. Beside attention_target_consecutive3, which repeats the whole episodes
# (the state after the drag as well, at 1.7x the time).
defaults:
  - /recipe/shared/attention_target@_here_
data:
  pick_after_drag_copies: 2
tracking:
  lever: attention_target_pick_halves
