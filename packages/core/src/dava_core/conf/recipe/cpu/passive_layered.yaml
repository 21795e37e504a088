# The cpu preset uses the quick recipe's model settings (docs/notebook/recipe-search.md).
defaults:
  - /recipe/quick/passive_layered@_here_
  - _self_
