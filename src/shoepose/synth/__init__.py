"""Synthetic data: the shoe class generator, the ray-cast renderer and the scene generators."""
