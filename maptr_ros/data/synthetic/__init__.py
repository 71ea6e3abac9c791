"""The synthetic nuScenes-like world: layouts, drives, rendering and the dataset of samples."""

from .dataset import RANDOMISED_VERSION, SPLITS, WORLD_VERSION, WORLDS, Scene, SyntheticDataset, make_scene

__all__ = [
    "RANDOMISED_VERSION",
    "SPLITS",
    "WORLDS",
    "WORLD_VERSION",
    "Scene",
    "SyntheticDataset",
    "make_scene",
]
