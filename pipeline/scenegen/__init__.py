"""Procedural scene generation: textures, the base-scene builder and the base-scene registry."""
