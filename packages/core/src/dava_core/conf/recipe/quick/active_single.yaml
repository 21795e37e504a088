# The quick recipe's model settings for this variant: the attention family's shared ones.
defaults:
  - /recipe/shared/attention_family@_here_
  - _self_
