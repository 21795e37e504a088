# @package _global_
# quick32 with the attention-target loss for every model that has heads (beyond the paper; its
# own Table I, `table1-quick32_target`, not mixed into the paper's rows): heads 0 and 1 of the
# four attention variants, and FCN Attention's keypoints 0 and 1, pulled onto the bottle and
# the tool's handle in the frame they see (model.alpha_target 1, the simulator's projections in
# the dataset's privileged/<part>_uv; docs/models.md). Vanilla FCN has no heads: its recipe is
# quick32's. On the selection layouts this lever (attention_target_32) put Active+Layered above
# the blind reference on picking over three seeds (docs/models.md, "Where it stands").
#   make table TABLE_PRESET=quick32_target SEEDS=0,1,2 TABLE_OVERRIDES="hydra.launcher.n_jobs=3 torch_threads=1"
defaults:
  - quick32
  - _self_
preset: quick32_target
