# quick32_target's recipe for this model (the preset adds only the 400 epochs).
defaults:
  - /recipe/quick32_target/fcn_attention@_here_
  - _self_
