# The attention-target loss of preset quick32_target, in one place: heads (FCN Attention:
# keypoints) 0 and 1 pulled onto the bottle and the tool's handle in the frame they see
# (docs/models.md). recipe/quick32_target/<model>.yaml include this file; so does the lever
# that measured it (sweeps/lever/attention_target.yaml).
model:
  alpha_target: 1.0
  target_heads: [object, tool_handle]
