# @package _global_
# Lever: heads 0 and 1 pulled onto the bottle and the tool's handle (the attention-target loss,
# docs/models.md). At 64x64 it put a head on the bottle in every seed (lever attention_target,
# fp32 recipe); here on the quick32 recipe, where seed 1 never finds it.
model:
  alpha_target: 1.0
  target_heads: [object, tool_handle]
tracking:
  lever: attention_target_32
