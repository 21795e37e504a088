# quick32's recipe for this model with the attention target (recipe/shared/attention_target.yaml).
defaults:
  - /recipe/quick32/active_single@_here_
  - /recipe/shared/attention_target@_here_
  - _self_
