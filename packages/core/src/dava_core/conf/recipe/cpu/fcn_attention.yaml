# The cpu preset uses the quick recipe's settings (docs/notebook/recipe-search.md).
defaults:
  - /recipe/quick/fcn_attention@_here_
  - _self_
