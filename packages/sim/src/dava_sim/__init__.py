"""dava_sim."""
