# The quick (and cpu) recipe's model settings for the four attention variants, in one place:
# recipe/quick/<variant>.yaml include this file (docs/notebook/recipe-search.md, "Training recipe").
model:
  alpha_feat: 0.0   # the bi-directional attention terms collapse the heads at lr 3e-3
  alpha_coord: 0.0
  query_norm: 3.16  # every head's query at the Passive queries' initial norm: the heads stay alive
  value_activation: tanh  # a_feat in [-1, 1]: linear values saturate the Layered feature LSTM
