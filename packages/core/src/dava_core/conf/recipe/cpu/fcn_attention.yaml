# The cpu preset uses the quick recipe's settings (docs/models.md).
defaults:
  - /recipe/quick/fcn_attention@_here_
  - _self_
