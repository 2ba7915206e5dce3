"""Worlds the interpreter acts in: the World protocol, the pybullet kitchen, a toy world."""
