"""Deterministic synthetic camera frames, stamps and rig for the node tests and the benchmark.

The publisher process and the test process both call these, so a test can recompute exactly the
images behind any published stamp and compare the node's output with :class:`MapPipeline`'s.
"""

from __future__ import annotations

import numpy as np

from maptr_ros.data.rig import nuscenes_rig

BASE_STAMP_NS = 1_700_000_000 * 1_000_000_000


def make_rig(scale: float = 0.2):
    """The nuScenes rig scaled to ``scale`` (0.2: 320x180 images) and ROS camera names."""
    rig = nuscenes_rig().scaled(scale)
    return rig, [n.lower() for n in rig.cam_names]


def stamp_ns(index: int, rate_hz: float) -> int:
    return BASE_STAMP_NS + int(round(index * 1e9 / rate_hz))


def frame_image(cam_index: int, index: int, width: int, height: int) -> np.ndarray:
    """A road-like BGR image (sky, grey road, white stripes moving with ``index``), uint8 (H, W, 3)."""
    img = np.empty((height, width, 3), np.uint8)
    horizon = height // 2
    img[:horizon] = (200, 170, 120)
    img[horizon:] = (90, 90, 90)
    cols = (np.arange(width) + 7 * index + 40 * cam_index) % 64 < 6
    img[horizon + height // 8 :, cols] = 250
    rng = np.random.default_rng(cam_index * 100_003 + index)
    noise = rng.integers(0, 24, (-(-height // 4), -(-width // 4), 1), dtype=np.uint8)
    img += np.kron(noise, np.ones((4, 4, 1), np.uint8))[:height, :width]
    return img
