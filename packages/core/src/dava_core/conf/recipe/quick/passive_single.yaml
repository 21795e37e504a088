# The quick recipe's model settings for this model (merged into model.*; docs/models.md).
alpha_feat: 0.0   # the bi-directional attention terms collapse the heads at lr 3e-3
alpha_coord: 0.0
