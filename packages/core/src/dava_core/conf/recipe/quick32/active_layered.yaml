# The quick recipe's settings for this variant, with the FCNs at strides 2, 2, 1: 32x32 frames
# give the 8x8 attention maps that 64x64 frames give at stride 2.
defaults:
  - /recipe/quick/active_layered@_here_
  - _self_
model:
  strides: [2, 2, 1]
