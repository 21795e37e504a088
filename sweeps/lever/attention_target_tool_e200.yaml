# @package _global_
# Lever: attention_target_e200 with only the tool's handle as a target (head 0); no head is
# told where the bottle is. Why: with preset quick32_target_e200 every model with heads has a
# head pulled onto the bottle, and on picking Active+Layered's ensembles are level with
# Passive+Layered's and FCN Attention's (75 / 79 / 75 of 90, reports/table1-quick32_target_e200-
# ensemble3/): the loss gives every attention model what the active query was to find unaided
# (the paper's picking gap, 27 against at most 3 of 30). Without the bottle target, picking
# measures whether a model's attention finds the bottle by itself; the handle target stays,
# since the drag needs the tool and it tells nothing about the bottle. Run alike for the three
# models that are level on picking there (Active+Layered, Passive+Layered, FCN Attention).
defaults:
  - /recipe/shared/attention_target@_here_
model:
  target_heads: [tool_handle]
trainer:
  max_epochs: 200
tracking:
  lever: attention_target_tool_e200
