# The blind reference (dava_core.evaluation.mean_plan.MeanPlanPolicy): each motion's mean training
# command sequence of data.path, replayed open loop; told the motion, sees no image and no joint.
# A cell that only evaluates (no training): a model counts as seeing only where it beats it.
name: mean_plan
