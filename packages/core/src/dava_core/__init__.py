"""dava_core."""
