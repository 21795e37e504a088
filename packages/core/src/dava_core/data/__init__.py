"""Demonstrations as training batches: the Lightning data module and the normaliser.

``datamodule``: :class:`DemoDataModule` reads the HDF5 dataset (:mod:`dava_sim.dataset`), splits
it, buckets equal-length episodes and augments; ``normalize``: joint/image scaling fitted on the
training split and stored in checkpoints.

May import: :mod:`dava_sim`, nothing else of dava_core (everything else builds on it).
"""
