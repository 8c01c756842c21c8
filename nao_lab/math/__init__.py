"""Small rotation and transform helpers shared by every layer."""
