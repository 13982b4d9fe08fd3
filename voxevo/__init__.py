"""voxevo: evolutionary design of voxel soft robots."""

__version__ = "0.1.0"
