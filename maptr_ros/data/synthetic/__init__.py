"""The synthetic nuScenes-like world: layouts, drives, rendering and the dataset of samples."""

from .dataset import WORLD_VERSION, Scene, SyntheticDataset, make_scene

__all__ = ["WORLD_VERSION", "Scene", "SyntheticDataset", "make_scene"]
