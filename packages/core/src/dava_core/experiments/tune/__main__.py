"""``python -m dava_core.experiments.tune``: the same as ``dava-tune``."""

from .cli import main

main()
