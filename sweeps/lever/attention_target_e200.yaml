# @package _global_
# Lever: the attention target of attention_target_32 trained 200 epochs instead of 100 (the
# cosine schedule stretched over them). Why: the quick32 fits make about 1,500 updates where the
# public SARNN setups that succeed make 16,000-50,000; without the target, 150 epochs fit better
# and dragged worse (lever images_32_e150), but with the heads held on the bottle and the handle
# the longer fit may sharpen the pick instead. Twice the time per fit.
defaults:
  - /recipe/shared/attention_target@_here_
trainer:
  max_epochs: 200
tracking:
  lever: attention_target_e200
