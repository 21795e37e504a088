"""Hydra config tree of dava (packaged data; compose with ``dava_core.conf`` as config module)."""
