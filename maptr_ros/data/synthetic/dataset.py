"""``SyntheticDataset``: drives through procedural layouts, rendered into the nuScenes rig.

Scene ``j`` of a split is generated from its own seed stream ``(seed, split, j)``, so splits never
share a layout and every sample is reproducible on its own (random access is cheap: a scene's
layout, drive and vehicles are cached, frames are rendered on demand).
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ...geometry import transform_from_rotation, yaw_matrix
from ..rig import Rig, nuscenes_rig
from .layout import Layout, generate_layout
from .ring_rig import body_tilt, lift_to_ground
from .trajectory import END_MARGIN, FRAME_RATE_HZ, place_vehicles, plan_route, sample_drive

SPLITS = {"train": 0x7472414E, "val": 0x76414C31}
# Bumped whenever the generated geometry or the rendering changes, so frame caches can tell.
WORLD_VERSION = 2
_BASE_TIME_US = 1_700_000_000_000_000
ARM_LENGTH = 200.0  # length of every road arm [m]


@dataclass
class Scene:
    """One drive: ``name``, ``layout``, ego ``poses`` (F,3) = (x, y, yaw), static ``vehicles``."""

    name: str
    layout: Layout
    poses: np.ndarray
    vehicles: list


def ego_pose_matrix(pose) -> np.ndarray:
    """ego2global (4,4) of a planar pose (x, y, yaw); the ground is z = 0."""
    return transform_from_rotation(yaw_matrix(pose[2]), (pose[0], pose[1], 0.0))


def _vectorise(layout: Layout, lidar2global: np.ndarray, with_centerline: bool) -> list:
    """GT vectors of the patch around ``lidar2global`` by the official rules (``map_gt``)."""
    from shapely.geometry import box

    from ..map_gt import ALL_CLASS_IDS, CENTERLINE, LaneRecord, patch_from_lidar2global, vectorize_local_map

    inputs = getattr(layout, "_gt_inputs", None)
    if inputs is None:
        lanes = [
            LaneRecord(
                lane.id,
                np.asarray(lane.line.coords),
                lane.polygon,
                tuple(lane.predecessors),
                tuple(lane.successors),
            )
            for lane in layout.lanes.values()
        ]
        inputs = (
            [d.line for d in layout.dividers if d.is_road_divider]
            + [d.line for d in layout.dividers if not d.is_road_divider],
            [c.polygon for c in layout.crossings],
            list(layout.drivable.geoms),
            lanes,
        )
        layout._gt_inputs = inputs
    dividers, crossings, roads, lanes = inputs
    patch = patch_from_lidar2global(lidar2global)
    near = box(patch.x - 40, patch.y - 40, patch.x + 40, patch.y + 40)  # cheap pre-filter
    class_ids = ALL_CLASS_IDS if with_centerline else tuple(c for c in ALL_CLASS_IDS if c != CENTERLINE)
    return vectorize_local_map(
        patch,
        dividers=[g for g in dividers if g.intersects(near)],
        ped_crossings=[g for g in crossings if g.intersects(near)],
        road_polygons=[g.intersection(near) for g in roads if g.intersects(near)],
        lanes=[r for r in lanes if r.polygon.intersects(near)],
        class_ids=class_ids,
    )


def make_scene(seed: int, split: str, index: int, frames: int, kind: str | None = None) -> Scene:
    """Scene ``index`` of ``split``: layout, drive of ``frames`` poses at 12 Hz and vehicles.

    The layout comes from the stream (seed, split, index, 0) alone, so it does not depend on
    ``frames`` (up to 80 frames; longer drives need longer roads); the drive and the vehicles have
    streams of their own."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (expected one of {sorted(SPLITS)})")

    def stream(k: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([int(seed), SPLITS[split], int(index), k]))

    name = f"syn-{split}-{int(seed)}-{int(index):05d}"
    drive = 12.0 * max(frames - 1, 1) / FRAME_RATE_HZ  # at the top speed
    layout = generate_layout(
        stream(0), name, kind, min_arm_length=max(ARM_LENGTH, drive + 2 * END_MARGIN + 40.0)
    )
    rng = stream(1)
    route, junction_s = plan_route(layout, rng)
    poses = sample_drive(route, junction_s, frames, rng)
    vehicles = place_vehicles(layout, poses, stream(2))
    return Scene(name, layout, poses, vehicles)


class SyntheticDataset:
    """Sequence of DESIGN.md samples: ``num_scenes`` drives of ``frames_per_scene`` frames at 12 Hz.

    ``image_scale`` renders smaller images directly (intrinsics scaled by it; 0.16 -> 256x144).
    ``with_depth`` adds ``depth`` (N,H,W); ``with_centerline`` keeps class-3 vectors;
    ``noise`` is the std of the additive pixel noise; ``kind`` fixes the layout kind; ``rig`` replaces
    the nuScenes rig (e.g. :func:`ring_rig`, 7 cameras). ``body_tilt_deg`` > 0 pitches and rolls the
    car body over the ground (:func:`body_tilt`, a per-drive phase): the cameras move with it and
    the GT vectors become (n, 3) points on the ground in the tilted lidar frame (3-D maps)."""

    def __init__(
        self,
        split: str = "train",
        num_scenes: int = 10,
        frames_per_scene: int = 20,
        seed: int = 0,
        image_scale: float = 1.0,
        with_depth: bool = True,
        with_centerline: bool = True,
        noise: float = 2.0,
        kind: str | None = None,
        rig: Rig | None = None,
        body_tilt_deg: float = 0.0,
    ):
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r} (expected one of {sorted(SPLITS)})")
        if num_scenes < 1 or frames_per_scene < 1:
            raise ValueError("num_scenes and frames_per_scene must be >= 1")
        if not 0.01 <= image_scale <= 2.0:
            raise ValueError(f"image_scale {image_scale} out of range [0.01, 2]")
        self.split, self.num_scenes, self.frames_per_scene = split, int(num_scenes), int(frames_per_scene)
        self.seed, self.image_scale, self.noise, self.kind = int(seed), float(image_scale), float(noise), kind
        self.with_depth, self.with_centerline = with_depth, with_centerline
        self.body_tilt_deg = float(body_tilt_deg)
        self.base_rig = rig if rig is not None else nuscenes_rig()
        self.rig = self.base_rig.scaled(self.image_scale) if self.image_scale != 1.0 else self.base_rig
        self._renderer = None
        self._scenes = OrderedDict()

    def __getstate__(self):  # worker processes rebuild the renderer and caches
        state = dict(self.__dict__)
        state["_renderer"], state["_scenes"] = None, OrderedDict()
        return state

    def __len__(self) -> int:
        return self.num_scenes * self.frames_per_scene

    @property
    def renderer(self):
        if self._renderer is None:
            from .renderer import Renderer

            self._renderer = Renderer(self.base_rig, self.image_scale, noise=self.noise)
        return self._renderer

    def scene(self, index: int) -> Scene:
        """Scene ``index`` (cached)."""
        if not 0 <= index < self.num_scenes:
            raise IndexError(f"scene {index} out of range (0..{self.num_scenes - 1})")
        if index not in self._scenes:
            self._scenes[index] = make_scene(self.seed, self.split, index, self.frames_per_scene, self.kind)
            while len(self._scenes) > 8:
                self._scenes.popitem(last=False)
        self._scenes.move_to_end(index)
        return self._scenes[index]

    def frame_pose(self, i: int) -> tuple:
        """(scene, frame index, ego2global (4,4)) of sample ``i``."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range (len {len(self)})")
        i %= len(self)
        scene = self.scene(i // self.frames_per_scene)
        k = i % self.frames_per_scene
        return scene, k, ego_pose_matrix(scene.poses[k])

    def tilt(self, i: int) -> np.ndarray | None:
        """The body tilt (4,4) of sample ``i`` (None without ``body_tilt_deg``)."""
        if self.body_tilt_deg <= 0:
            return None
        scene, k, _ = self.frame_pose(i)
        phase = float(np.random.default_rng(zlib.crc32(scene.name.encode())).uniform(0, 2 * np.pi))
        return body_tilt(k, phase, self.body_tilt_deg)

    def ground_truth(self, i: int) -> dict:
        """The sample without images (token, scene, timestamp, calibration, vectors): cheap."""
        scene, k, ego2global = self.frame_pose(i)
        tilt = self.tilt(i)
        if tilt is not None:  # the body (base_link) over the ground-aligned frame
            ego2global = ego2global @ tilt
        lidar2global = ego2global @ self.rig.lidar2ego
        vectors = _vectorise(scene.layout, lidar2global, self.with_centerline)
        if tilt is not None:
            vectors = lift_to_ground(vectors, lidar2global)
        return {
            "token": f"{scene.name}-{k:03d}",
            "scene": scene.name,
            "timestamp": _BASE_TIME_US
            + (i // self.frames_per_scene) * 10**9
            + int(round(k * 1e6 / FRAME_RATE_HZ)),
            "cam_names": list(self.rig.cam_names),
            "intrinsics": self.rig.intrinsics.copy(),
            "cam2ego": self.rig.cam2ego.copy(),
            "lidar2ego": self.rig.lidar2ego.copy(),
            "ego2global": ego2global,
            "vectors": vectors,
        }

    def __getitem__(self, i: int) -> dict:
        sample = self.ground_truth(i)
        scene, k, ego2global = self.frame_pose(i)
        rng = np.random.default_rng(
            np.random.SeedSequence([self.seed, SPLITS[self.split], i // self.frames_per_scene, k, 7])
        )
        images, depth = self.renderer.render(
            scene.layout, ego2global, scene.vehicles, rng, self.with_depth, self.tilt(i)
        )
        sample["images"] = images
        if self.with_depth:
            sample["depth"] = depth
        return sample

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]
