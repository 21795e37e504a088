# @package _global_
# Lever: heads 0 and 1 pulled onto the bottle and the tool's handle (the attention-target loss,
# docs/models.md; the settings of recipe/shared/attention_target.yaml, which preset
# quick32_target applies to every model with heads). At 64x64 (lever attention_target, fp32
# recipe) it did not move the pool; on quick32 (this file, 2026-12-24) it put Active+Layered
# above the blind reference on picking over three seeds.
defaults:
  - /recipe/shared/attention_target@_here_
tracking:
  lever: attention_target_32
