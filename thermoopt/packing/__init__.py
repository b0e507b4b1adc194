"""Packings: the thermo-mechanical equilibrium of 2-D and 3-D sphere packings (MODEL.md, "Packings")."""
from .geometry import SIDES, Packing

__all__ = ["Packing", "SIDES"]
