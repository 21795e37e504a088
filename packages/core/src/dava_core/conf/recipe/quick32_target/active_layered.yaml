# quick32's recipe for this model with heads 0 and 1 pulled onto the bottle and the tool's
# handle (experiment/quick32_target.yaml).
defaults:
  - /recipe/quick32/active_layered@_here_
  - _self_
model:
  alpha_target: 1.0
  target_heads: [object, tool_handle]
