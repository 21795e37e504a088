# @package _global_
# Lever: the attention target of attention_target_32 trained 400 epochs (the cosine schedule
# stretched over them), about 10,000 updates. Why: 200 epochs (attention_target_e200) lifted
# consecutive by 26 points over 100 in every seed and kept the drag; the public SARNN setups
# that succeed train 16,000-50,000 updates. Four times the time of a 100-epoch fit.
defaults:
  - /recipe/shared/attention_target@_here_
trainer:
  max_epochs: 400
tracking:
  lever: attention_target_e400
