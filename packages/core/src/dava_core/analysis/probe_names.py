"""The attention probe's metric names, in a module that imports nothing: the reports and
``dava-progress`` read them without loading torch (:mod:`dava_core.analysis.attention_targets`
logs them)."""

PROBE_PREFIX = "attention"
OBJECT_R2 = f"{PROBE_PREFIX}/object_r2"  # R^2 of the bottle's first-frame image position
