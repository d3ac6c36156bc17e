"""Point cloud to fabric OBB, obstacle top-surface segmentation, and their nodes."""
