"""Training on nuScenes through the devkit path (generated nuScenes-format fixture) and the LiDAR
depth targets."""

import numpy as np
import pytest
import torch
from nuscenes_fixture import make_nuscenes_fixture
from test_train_cli import SMALL_SET

from maptr_ros.model import get_config, load_model_file
from maptr_ros.tools import train as cli
from maptr_ros.train.sources import DataConfig, open_split
from maptr_ros.train.targets import lidar_depth_maps

pytestmark = pytest.mark.slow  # a training run on the fixture


def test_lidar_depth_maps_projection():
    k = np.array([[100.0, 0, 80], [0, 100.0, 45], [0, 0, 1]])
    cam2lidar = np.eye(4)
    pts = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 5.0], [1.0, 0.5, 10.0], [0.0, 0.0, 40.0], [0, 0, -3.0]])
    d = lidar_depth_maps(pts, cam2lidar[None], k[None], (90, 160))
    assert d.shape == (1, 90, 160)
    assert d[0, 45, 80] == 5.0  # nearest of the two points on the axis
    assert d[0, 50, 90] == 10.0  # (1, 0.5, 10) -> u = 80 + 10, v = 45 + 5
    assert (d > 0).sum() == 2  # beyond 35 m and behind the camera dropped


def test_nuscenes_source_and_training_smoke(tmp_path):
    torch.set_num_threads(1)
    info = make_nuscenes_fixture(tmp_path / "nusc")
    cfg = get_config("tiny", input_size=(128, 72), img_scale=0.08)
    data = DataConfig(source="nuscenes", dataroot=info["dataroot"], version=info["version"])
    samples, source = open_split(data, "train", cfg)
    assert len(samples) == 3 and source["source"] == "nuscenes"
    s = samples[0]
    w, h = info["image_size"]
    assert s["depth"].shape == (6, h, w)
    valid = s["depth"][s["depth"] > 0]
    assert valid.size > 0 and valid.min() >= 1.0 and valid.max() < 35.0
    out = tmp_path / "run"
    args = [
        "--out",
        str(out),
        *SMALL_SET,
        "--dataset",
        "nuscenes",
        "--dataroot",
        info["dataroot"],
        "--version",
        info["version"],
        "--cache-root",
        str(tmp_path / "cache"),
        "--max-iters",
        "2",
        "--batch-size",
        "2",
        "--eval-every",
        "0",
        "--threads",
        "1",
        "--no-progress",
        "--export",
        str(tmp_path / "m.pt"),
    ]
    assert cli.main(args) == 0
    model, cfg2, meta = load_model_file(str(tmp_path / "m.pt"))
    assert meta["iterations"] == 2 and meta["val_frames"] == 2  # the fixture's mini_val scene
    cached = np.load(next((tmp_path / "cache").glob("nuscenes_*_train_*")) / "min_depth.npy")
    assert (cached > 0).any()
