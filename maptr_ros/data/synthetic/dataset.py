"""``SyntheticDataset``: drives through procedural layouts, rendered into the nuScenes rig.

Scene ``j`` of a split is generated from its own seed stream ``(seed, split, j)``, so splits never
share a layout and every sample is reproducible on its own (random access is cheap: a scene's
layout, drive and vehicles are cached, frames are rendered on demand).

Two worlds:

- ``world="fixed"``: the world as it always was: one rig, the layout's own paint, no sensor
  effects.
- ``world="randomised"``: per scene the layout is re-painted (``appearance.apply_appearance``,
  stream 3; a style without vehicles drops the parked cars), the rig is varied
  (``rig_variation.vary_rig``, stream 4) and a camera model drawn (``sensor.sample_sensor``,
  stream 5), applied to every frame after rendering with the frame's rng. The ground truth never
  changes with any of it: it is in the LiDAR frame, whose pose the rig variation keeps.

Splits: ``train``, ``val`` and ``holdout``, each with its own layout seeds. In the randomised world
``holdout`` is the style holdout: the appearance family "holdout" and the one holdout rig, both
never used by a train or val scene (those draw the family "train").
"""

from __future__ import annotations

import zlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ...geometry import transform_from_rotation, yaw_matrix
from ..rig import Rig, nuscenes_rig
from . import exact
from .layout import Layout, generate_layout
from .ring_rig import body_tilt, lift_to_ground
from .trajectory import END_MARGIN, FRAME_RATE_HZ, place_vehicles, plan_route, sample_drive

SPLITS = {"train": 0x7472414E, "val": 0x76414C31, "holdout": 0x484F4C44}
WORLDS = ("fixed", "randomised")
# Bumped whenever the generated geometry or the rendering changes, so frame caches can tell.
WORLD_VERSION = 2
# Bumped whenever the randomisation (appearance, rig variation, sensor effects) changes; only the
# randomised world's caches carry it.
RANDOMISED_VERSION = 1
_BASE_TIME_US = 1_700_000_000_000_000
ARM_LENGTH = 200.0  # length of every road arm [m]


@dataclass
class Scene:
    """One drive: ``name``, ``layout``, ego ``poses`` (F,3) = (x, y, yaw), static ``vehicles``;
    in the randomised world also the scene's own ``rig`` (full resolution) and ``sensor`` effects."""

    name: str
    layout: Layout
    poses: np.ndarray
    vehicles: list
    rig: Rig | None = None
    sensor: object | None = None  # sensor.SensorEffects


def family_of(split: str) -> str:
    """The appearance family of a split: "holdout" for the style-holdout split, else "train"."""
    return "holdout" if split == "holdout" else "train"


def scene_stream(seed: int, split: str, index: int, k: int) -> np.random.Generator:
    """The random stream ``k`` of scene ``index`` of ``split`` (0 layout, 1 drive, 2 vehicles,
    3 appearance, 4 rig, 5 sensor)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), SPLITS[split], int(index), k]))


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
        return scene_stream(seed, split, index, k)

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


def randomise_scene(scene: Scene, seed: int, split: str, index: int, base_rig: Rig) -> Scene:
    """The randomised-world version of scene ``index`` (in place, returned): the layout re-painted
    (stream 3), no vehicles when its new style has none, the scene's rig varied from ``base_rig``
    (stream 4) and its camera model (stream 5); the family follows the split (:func:`family_of`)."""
    from .appearance import apply_appearance
    from .rig_variation import vary_rig
    from .sensor import sample_sensor

    family = family_of(split)
    apply_appearance(scene.layout, scene_stream(seed, split, index, 3), family)
    if not scene.layout.style.get("vehicles", True):
        scene.vehicles = []
    scene.rig = vary_rig(base_rig, scene_stream(seed, split, index, 4), family)
    scene.sensor = sample_sensor(scene_stream(seed, split, index, 5), family)
    return scene


class SyntheticDataset:
    """Sequence of DESIGN.md samples: ``num_scenes`` drives of ``frames_per_scene`` frames at 12 Hz.

    ``image_scale`` renders smaller images directly (intrinsics scaled by it; 0.16 -> 256x144).
    ``with_depth`` adds ``depth`` (N,H,W); ``with_centerline`` keeps class-3 vectors;
    ``noise`` is the std of the additive pixel noise; ``kind`` fixes the layout kind; ``rig`` replaces
    the nuScenes rig (e.g. :func:`ring_rig`, 7 cameras). ``body_tilt_deg`` > 0 pitches and rolls the
    car body over the ground (:func:`body_tilt`, a per-drive phase): the cameras move with it and
    the GT vectors become (n, 3) points on the ground in the tilted lidar frame (3-D maps).
    ``world``: "fixed" (the default) or "randomised" (see the module docstring): then every scene
    has its own rig (``scene_rig``), its samples carry that rig's calibration and image size."""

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
        world: str = "fixed",
    ):
        if world not in WORLDS:
            raise ValueError(f"unknown world {world!r} (expected one of {WORLDS})")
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
        self.world = world
        self._renderer = None
        self._scenes = OrderedDict()
        self._scene_renderers = OrderedDict()  # randomised world: scene name -> Renderer

    def __getstate__(self):  # worker processes rebuild the renderers and caches
        state = dict(self.__dict__)
        state["_renderer"], state["_scenes"], state["_scene_renderers"] = None, OrderedDict(), OrderedDict()
        return state

    def __len__(self) -> int:
        return self.num_scenes * self.frames_per_scene

    @property
    def renderer(self):
        if self._renderer is None:
            from .renderer import Renderer

            self._renderer = Renderer(self.base_rig, self.image_scale, noise=self.noise)
        return self._renderer

    def renderer_for(self, scene: Scene):
        """The renderer of ``scene``'s rig: the dataset's one, or in the randomised world the scene's
        own (the last two are kept: their per-camera lookups take a moment to build)."""
        if scene.rig is None:
            return self.renderer
        if scene.name not in self._scene_renderers:
            from .renderer import Renderer

            self._scene_renderers[scene.name] = Renderer(scene.rig, self.image_scale, noise=self.noise)
            while len(self._scene_renderers) > 2:
                self._scene_renderers.popitem(last=False)
        self._scene_renderers.move_to_end(scene.name)
        return self._scene_renderers[scene.name]

    def scene_rig(self, scene: Scene) -> Rig:
        """The rig (at the rendered image size) that ``scene``'s frames are seen through."""
        if scene.rig is None:
            return self.rig
        return scene.rig.scaled(self.image_scale) if self.image_scale != 1.0 else scene.rig

    def scene(self, index: int) -> Scene:
        """Scene ``index`` (cached)."""
        if not 0 <= index < self.num_scenes:
            raise IndexError(f"scene {index} out of range (0..{self.num_scenes - 1})")
        if index not in self._scenes:
            scene = make_scene(self.seed, self.split, index, self.frames_per_scene, self.kind)
            if self.world == "randomised":
                scene = randomise_scene(scene, self.seed, self.split, index, self.base_rig)
            self._scenes[index] = scene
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
            ego2global = exact.matmul(ego2global, tilt)
        rig = self.scene_rig(scene)
        lidar2global = exact.matmul(ego2global, rig.lidar2ego)
        vectors = _vectorise(scene.layout, lidar2global, self.with_centerline)
        if tilt is not None:
            vectors = lift_to_ground(vectors, lidar2global)
        return {
            "token": f"{scene.name}-{k:03d}",
            "scene": scene.name,
            "timestamp": _BASE_TIME_US
            + (i // self.frames_per_scene) * 10**9
            + int(round(k * 1e6 / FRAME_RATE_HZ)),
            "cam_names": list(rig.cam_names),
            "intrinsics": rig.intrinsics.copy(),
            "cam2ego": rig.cam2ego.copy(),
            "lidar2ego": rig.lidar2ego.copy(),
            "ego2global": ego2global,
            "vectors": vectors,
        }

    def __getitem__(self, i: int) -> dict:
        sample = self.ground_truth(i)
        scene, k, ego2global = self.frame_pose(i)
        rng = np.random.default_rng(
            np.random.SeedSequence([self.seed, SPLITS[self.split], i // self.frames_per_scene, k, 7])
        )
        images, depth = self.renderer_for(scene).render(
            scene.layout, ego2global, scene.vehicles, rng, self.with_depth, self.tilt(i)
        )
        if scene.sensor is not None:
            from .sensor import apply_sensor

            images = [apply_sensor(im, scene.sensor, rng) for im in images]
        sample["images"] = images
        if self.with_depth:
            sample["depth"] = depth
        return sample

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]
