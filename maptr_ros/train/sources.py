"""Where training frames come from: the synthetic world or nuScenes (through the devkit)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from ..model.config import ModelConfig
from ..vocabulary import AV2_CAM_NAMES

SOURCES = ("synthetic", "nuscenes")
WORLDS = ("fixed", "randomised")  # synthetic worlds (maptr_ros.data.synthetic.dataset.WORLDS)
SYNTHETIC_BODY_TILT_DEG = 2.0  # body pitch amplitude of the synthetic world for 3-D map models


@dataclass
class DataConfig:
    """Which frames to train and validate on."""

    source: str = "synthetic"
    # synthetic world: train and val layouts never overlap (the world guarantees it per split)
    train_scenes: int = 60
    train_frames_per_scene: int = 40
    val_scenes: int = 20
    val_frames_per_scene: int = 10
    seed: int = 0
    # "fixed" (the one rig and paint of the original world) or "randomised" (per scene
    # appearance, rig and camera model; split "holdout" is then the style holdout)
    world: str = "fixed"
    # with world "randomised": this many scenes of the fixed world join the training split (so the
    # model keeps the original look while it learns the randomised ones); val stays randomised
    mix_fixed_scenes: int = 0
    # nuScenes
    dataroot: str = ""
    version: str = "v1.0-trainval"
    cache_root: str = "runs/cache"
    cache_workers: int = 1  # processes preparing the frame cache


def open_split(data: DataConfig, split: str, cfg: ModelConfig):
    """-> (samples: a sequence of DESIGN.md sample dicts, source: JSON-able description)."""
    if data.source == "synthetic":
        from ..data.synthetic import RANDOMISED_VERSION, WORLD_VERSION, SyntheticDataset

        if data.world not in WORLDS:
            raise ValueError(f"unknown synthetic world {data.world!r}; expected one of {WORLDS}")
        scenes = data.train_scenes if split == "train" else data.val_scenes
        frames = data.train_frames_per_scene if split == "train" else data.val_frames_per_scene
        source = {
            "source": "synthetic",
            "split": split,
            "num_scenes": scenes,
            "frames_per_scene": frames,
            "seed": data.seed,
            "image_scale": cfg.img_scale,
            "world_version": WORLD_VERSION,
        }
        if data.world != "fixed":  # only then: the fixed world's caches keep their identity
            source["world"] = data.world
            source["randomised_version"] = RANDOMISED_VERSION
        rig, tilt = None, 0.0
        if tuple(cfg.cam_names) == AV2_CAM_NAMES:  # the 7-camera ring rig
            from ..data.synthetic.ring_rig import ring_rig

            rig = ring_rig()
            source["rig"] = "ring7"
        if cfg.code_size == 3:  # 3-D maps: the body pitches and rolls, the ground has height
            tilt = SYNTHETIC_BODY_TILT_DEG
            source["body_tilt_deg"] = tilt
        return SyntheticDataset(
            split=split,
            num_scenes=scenes,
            frames_per_scene=frames,
            seed=data.seed,
            image_scale=cfg.img_scale,
            rig=rig,
            body_tilt_deg=tilt,
            world=data.world,
        ), source
    if data.source == "nuscenes":
        if not data.dataroot:
            raise ValueError("nuScenes training needs --dataroot (the nuScenes directory)")
        from ..data import nuscenes as nusc_data

        samples = LidarDepthSamples(nusc_data.NuScenesSamples(data.dataroot, data.version, split=split))
        source = {"source": "nuscenes", "split": split, "dataroot": data.dataroot, "version": data.version}
        return samples, source
    raise ValueError(f"unknown data source {data.source!r}; expected one of {SOURCES}")


class LidarDepthSamples(Sequence):
    """nuScenes samples with the depth GT of the official pipeline added (``depth`` (N,H,W) from the
    key frame's LIDAR_TOP points projected into every camera through ``cam2lidar``)."""

    def __init__(self, samples):
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        from nuscenes.utils.data_classes import LidarPointCloud

        from .targets import lidar_depth_maps

        s = self.samples[i]
        if s.get("depth") is None and s.get("lidar_path") and s.get("images") is not None:
            try:
                pc = LidarPointCloud.from_file(s["lidar_path"])
            except (OSError, ValueError) as e:
                raise ValueError(
                    f"{s['lidar_path']}: cannot read the LiDAR points of sample {s['token']}: {e}"
                ) from e
            s["depth"] = lidar_depth_maps(
                pc.points[:3].T, s["cam2lidar"], s["intrinsics"], s["images"][0].shape[:2]
            )
        return s


def fixed_share(data: DataConfig) -> DataConfig | None:
    """The data config of the fixed-world scenes mixed into a randomised training split, or None."""
    if data.source != "synthetic" or data.world == "fixed" or data.mix_fixed_scenes <= 0:
        return None
    return replace(data, world="fixed", train_scenes=data.mix_fixed_scenes, mix_fixed_scenes=0)


def cache_dir_for(data: DataConfig, split: str, cfg: ModelConfig) -> str:
    """A cache directory name that identifies the frames (a changed setting gets a new directory)."""
    import os

    if data.source == "synthetic":
        scenes = data.train_scenes if split == "train" else data.val_scenes
        frames = data.train_frames_per_scene if split == "train" else data.val_frames_per_scene
        world = "" if data.world == "fixed" else f"{data.world}_"
        name = f"synthetic_{world}{split}_s{scenes}x{frames}_seed{data.seed}_{cfg.input_size[0]}x{cfg.input_size[1]}"
    else:
        name = f"nuscenes_{data.version}_{split}_{cfg.input_size[0]}x{cfg.input_size[1]}"
    fw, fh = cfg.feat_size
    name += f"_f{fw}x{fh}_bev{cfg.bev_w}x{cfg.bev_h}_c{cfg.num_classes}"
    return os.path.join(data.cache_root, name)
