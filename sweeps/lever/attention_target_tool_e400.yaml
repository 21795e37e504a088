# @package _global_
# Lever: attention_target_tool_e200 (the handle the only target, no head told where the bottle
# is) trained 400 epochs, about 10,000 updates. Why: at 200 epochs no model's head lands on the
# bottle without its target (dava-roles --lever attention_target_tool_e200: no head of any
# model within 0.1 of the object in closed loop) and every model picks at the blind's level;
# the paper's active query finds the bottle unaided after 15,000 epochs. Whether twice the
# updates let Active+Layered's query find it is the first thing to measure; Passive+Layered
# and FCN Attention follow only if it does. Twice the time of an e200 fit.
defaults:
  - /recipe/shared/attention_target@_here_
model:
  target_heads: [tool_handle]
trainer:
  max_epochs: 400
tracking:
  lever: attention_target_tool_e400
