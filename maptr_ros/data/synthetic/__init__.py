"""The synthetic nuScenes-like world: layouts, drives, rendering and the dataset of samples."""
from .dataset import Scene, SyntheticDataset, make_scene

__all__ = ["Scene", "SyntheticDataset", "make_scene"]
