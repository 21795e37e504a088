"""dava_baselines."""
