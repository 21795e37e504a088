# @package _global_
# Lever: the attention target of attention_target_32 without joint dropout (the recipe holds the
# input joints of 70% of the training sequences at their first frame so that the motion must be
# read from the image). Why: with the target loss the heads read the bottle in every seed, so the
# image is read anyway; the measured joints tell the arm's place exactly, which the pick's last
# centimetres need (its failed picks close 2-8 cm off the bottle, 2026-12-24).
defaults:
  - /recipe/shared/attention_target@_here_
data:
  augment:
    joint_dropout: 0.0
tracking:
  lever: attention_target_joints
