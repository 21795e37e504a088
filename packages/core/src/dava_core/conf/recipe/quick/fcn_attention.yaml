# The quick recipe for FCN Attention: the preset's, without the image hold. Held first frames
# stop this model from learning (docs/notebook/recipe-search.md, "Training recipe": validation joint loss 1.3e-2
# at epoch 39 with them, 3.6e-3 without; onset R^2 -3.8 against -0.45), while the attention
# family needs them to choose the motion from the first frame.
data:
  augment:
    image_hold: 0.0
