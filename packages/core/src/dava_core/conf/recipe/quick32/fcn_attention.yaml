# The quick recipe for FCN Attention (its strides 2, 1, 1 give 16x16 keypoint maps at 32x32).
defaults:
  - /recipe/quick/fcn_attention@_here_
  - _self_
