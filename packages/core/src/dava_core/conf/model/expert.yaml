# The scripted expert (dava_core.evaluation.expert_policy.ExpertPolicy): privileged, plans from the
# simulator state. A cell that only evaluates (no training, no dataset): the reference column.
name: expert
