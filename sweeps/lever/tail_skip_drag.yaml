# @package _global_
# Lever: no tail hold after a drag. The recipe continues every training sequence 12 steps at its
# final rest; after a drag that teaches "stay at neutral" while the consecutive motion, from the
# same state, picks on: a label clash at the very state the consecutive pick starts from.
#   dava-train --multirun --config-dir sweeps --config-name table1 experiment=quick32 \
#       model=active_layered seed=0,1,2 eval.layout_set=selection \
#       tracking.experiment=levers-quick +lever=tail_skip_drag
data:
  augment:
    tail_hold_skip: [dragging]
tracking:
  lever: tail_skip_drag
