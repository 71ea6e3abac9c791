"""Argoverse 2 sensor logs + their vector maps -> the sample dict of the nuScenes loader (3-D GT).

The files are read directly (``pyarrow`` for the feather tables, ``json`` for the map): the
``av2`` devkit is not used, because it requires ``opencv-python`` (which would replace this
project's ``opencv-python-headless`` build of ``cv2``), numba, kornia, polars and PyAV. Layout of
one log (the AV2 sensor dataset, ``<root>/<split>/<log_id>/``)::

    calibration/intrinsics.feather            sensor_name, fx_px, fy_px, cx_px, cy_px, k1..k3,
                                              height_px, width_px
    calibration/egovehicle_SE3_sensor.feather sensor_name, qw, qx, qy, qz, tx_m, ty_m, tz_m
    city_SE3_egovehicle.feather               timestamp_ns, qw, qx, qy, qz, tx_m, ty_m, tz_m
    map/log_map_archive_*.json                lane_segments, pedestrian_crossings, drivable_areas
    sensors/cameras/<ring camera>/<timestamp_ns>.jpg

Frames: one per ``ring_front_center`` image; every other ring camera contributes its image
nearest in time (a frame whose nearest image is more than ``max_offset_ms`` away is skipped); the
ego pose is the one nearest to the front image. The model's frame is the ego frame (x forward,
y left, z up: AV2 sweeps are ego-frame), so ``lidar2ego`` is the identity, as in the official
AV2 configs (pc_range x [-30, 30] forward, y [-15, 15], z [-5, 3]).

GT (3-D, in the ego frame; the official AV2 rules as MapTRv2's converter applies them, read
from the paper and the dataset's map format): the map is moved into the ego frame with the full
SE(3) pose, then cut by the 60 m (x) x 30 m (y) patch; heights are kept (shapely keeps and
interpolates z when it cuts):

* divider: the lane boundaries that carry paint (``*_lane_mark_type`` not ``NONE``), each shared
  boundary once, cut by the patch;
* ped_crossing: the polygon ``edge1 + reversed(edge2)``, cut by the patch, union, rings
  clockwise, cut by a box 0.2 m larger than the patch (as for nuScenes);
* boundary: the union of the drivable areas, rings (exterior clockwise, holes counter-clockwise)
  cut by a box 0.2 m smaller than the patch, merged;
* centerline: not produced yet (3-class models only).

Each vector names the map element it comes from (``"source"``): ``lane_segment <id>
<side>_lane_boundary`` for a divider, ``pedestrian_crossing <id>`` for a crossing ring that only
one crossing of the map forms, None where the ring is a union of several crossings and for the
boundaries (a union of drivable areas). :class:`AV2Identities` turns these into GT instance ids
that stay the same across the frames of a log.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from shapely import ops
from shapely.geometry import LineString, Polygon, box

from ..geometry import invert_rigid, transform_from_quat_wxyz, transform_points
from ..vocabulary import AV2_CAM_NAMES, CLASS_IDS
from .gt_identity import GtIdentities
from .map_gt import _line_parts, _polygon_parts, _rings_to_instances

PATCH_X = 60.0  # along the ego x axis (forward)
PATCH_Y = 30.0  # along the ego y axis (left)
MARGIN_PED = 0.2
MARGIN_BOUNDARY = -0.2
MAX_OFFSET_MS = 25.0  # half the 20 Hz camera period
ANCHOR_CAMERA = AV2_CAM_NAMES[0]


class AV2FormatError(ValueError):
    """A log file that does not read as AV2: the message names the file and the problem."""


def read_feather(path: Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The named columns of a feather table as numpy arrays; errors name the file."""
    import pyarrow.feather as feather

    path = Path(path)
    if not path.is_file():
        raise AV2FormatError(f"{path}: missing")
    try:
        table = feather.read_table(str(path))
    except Exception as e:  # pyarrow raises its own error classes
        raise AV2FormatError(f"{path}: not a feather table ({type(e).__name__}: {e})") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise AV2FormatError(f"{path}: no column(s) {', '.join(missing)}")
    return {c: table.column(c).to_numpy(zero_copy_only=False) for c in columns}


def _poses(t: dict, n: int) -> np.ndarray:
    out = np.empty((n, 4, 4))
    for i in range(n):
        q = (t["qw"][i], t["qx"][i], t["qy"][i], t["qz"][i])
        out[i] = transform_from_quat_wxyz((t["tx_m"][i], t["ty_m"][i], t["tz_m"][i]), q)
    return out


_POSE_COLUMNS = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def _xyz(points, where: str) -> np.ndarray:
    try:
        arr = np.array([[float(p["x"]), float(p["y"]), float(p["z"])] for p in points], np.float64)
    except (KeyError, TypeError, ValueError):
        raise AV2FormatError(f"{where}: points must be a list of {{x, y, z}}") from None
    if len(arr) < 2:
        raise AV2FormatError(f"{where}: needs at least 2 points")
    return arr


@dataclass
class AV2Map:
    """A log's vector map in city coordinates: painted lane boundaries (n,3) (each once), ped
    crossing polygons (n,3) and drivable-area rings (n,3); the map element each divider and
    crossing is (``*_sources``, module docstring)."""

    dividers: list
    ped_crossings: list
    drivable_areas: list
    divider_sources: list = field(default_factory=list)
    ped_crossing_sources: list = field(default_factory=list)

    @classmethod
    def from_json(cls, path: Path) -> AV2Map:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise AV2FormatError(f"{path}: not a readable map archive ({e})") from None
        for key in ("lane_segments", "pedestrian_crossings", "drivable_areas"):
            if not isinstance(data.get(key), dict):
                raise AV2FormatError(f"{path}: no '{key}' table")
        dividers, divider_sources, seen = [], [], set()
        for lid, lane in data["lane_segments"].items():
            for side in ("left", "right"):
                mark = lane.get(f"{side}_lane_mark_type", "NONE")
                if mark == "NONE":
                    continue
                pts = _xyz(lane.get(f"{side}_lane_boundary"), f"{path}: lane {lid} {side} boundary")
                key = tuple(np.round(pts, 2).ravel())
                rev = tuple(np.round(pts[::-1], 2).ravel())
                if key in seen or rev in seen:  # a boundary two neighbouring lanes share
                    continue
                seen.add(key)
                dividers.append(pts)
                divider_sources.append(f"lane_segment {lid} {side}_lane_boundary")
        peds, ped_sources = [], []
        for pid, pc in data["pedestrian_crossings"].items():
            e1 = _xyz(pc.get("edge1"), f"{path}: ped crossing {pid} edge1")
            e2 = _xyz(pc.get("edge2"), f"{path}: ped crossing {pid} edge2")
            peds.append(np.concatenate([e1, e2[::-1]]))
            ped_sources.append(f"pedestrian_crossing {pid}")
        areas = [
            _xyz(da.get("area_boundary"), f"{path}: drivable area {did}")
            for did, da in data["drivable_areas"].items()
        ]
        return cls(dividers, peds, areas, divider_sources, ped_sources)

    def vectors(self, ego2city: np.ndarray, class_ids=(0, 1, 2)) -> list[dict]:
        """GT of one frame: ``[{"cls": id, "pts": (n, 3) float64 ego-frame metres, "source": str |
        None}, ...]`` in class order (module docstring)."""
        to_ego = invert_rigid(ego2city)
        patch = box(-PATCH_X / 2, -PATCH_Y / 2, PATCH_X / 2, PATCH_Y / 2)
        out = []  # (class id, geometry, source)

        def polygons(rings, sources):
            polys = []  # (part of a polygon inside the patch, its source)
            for r, src in zip(rings, sources):
                p = Polygon(transform_points(to_ego, r))
                if p.is_valid and p.intersects(patch):
                    polys.extend((part, src) for part in _polygon_parts(p.intersection(patch)))
            return polys

        def margin_box(m):
            return box(-PATCH_X / 2 - m, -PATCH_Y / 2 - m, PATCH_X / 2 + m, PATCH_Y / 2 + m)

        def ring_source(line, polys):
            """The one source whose polygon outline the ring ``line`` runs along, else None."""
            on = {src for part, src in polys if part.exterior.distance(line) < 1e-6}
            return on.pop() if len(on) == 1 else None

        if CLASS_IDS["divider"] in class_ids:
            sources = self.divider_sources or [None] * len(self.dividers)
            for line, src in zip(self.dividers, sources):
                cut = LineString(transform_points(to_ego, line)).intersection(patch)
                out += [(CLASS_IDS["divider"], p, src) for p in _line_parts(cut)]
        if CLASS_IDS["ped_crossing"] in class_ids:
            peds = polygons(self.ped_crossings, self.ped_crossing_sources or [None] * len(self.ped_crossings))
            if peds:
                rings = _rings_to_instances(ops.unary_union([p for p, _ in peds]), margin_box(MARGIN_PED))
                out += [(CLASS_IDS["ped_crossing"], r, ring_source(r, peds)) for r in rings]
        if CLASS_IDS["boundary"] in class_ids:
            areas = polygons(self.drivable_areas, [None] * len(self.drivable_areas))
            if areas:
                union = ops.unary_union([p for p, _ in areas])
                rings = _rings_to_instances(union, margin_box(MARGIN_BOUNDARY))
                out += [(CLASS_IDS["boundary"], r, None) for r in rings]
        vectors = []
        for cls, geom, src in out:
            pts = np.asarray(geom.coords, np.float64)
            if pts.shape[1] == 2:  # shapely lost the height of a cut point: cannot happen with GEOS >= 3.9
                raise AV2FormatError("a cut map element lost its height")
            if len(pts) >= 2:
                vectors.append({"cls": int(cls), "pts": pts, "source": src})
        return vectors


class AV2Identities:
    """GT instance ids (from 1) for the frames of one log, frame after frame.

    A vector that names its map element (``"source"``) takes that element's id, the same in every
    frame (where one element gives several pieces in a frame, the first one; the others are
    treated like unnamed vectors). The unnamed ones are paired with what was seen before by
    :class:`maptr_ros.data.gt_identity.GtIdentities` (the nuScenes converter's matching), on their
    city-frame x/y. Both draw from one counter, so ids never collide.
    """

    def __init__(self):
        self.matching = GtIdentities()
        self.by_source: dict[str, int] = {}

    def assign(self, vectors: list, ego2city: np.ndarray) -> list:
        """Set ``"instance_id"`` of every vector of one frame (``AV2Map.vectors``, ego frame at
        ``ego2city`` (4, 4)) in place; returns ``vectors``."""
        named, rest = [], []
        for v in vectors:
            src = v.get("source")
            if src is not None and src not in {n["source"] for n in named}:
                named.append(v)
            else:
                rest.append(v)
        # the matching's frame is the patch frame of a pose; with the identity it is the city frame
        city = [{"cls": v["cls"], "pts": transform_points(ego2city, v["pts"])} for v in rest]
        self.matching.assign(city, np.eye(4))
        for v, c in zip(rest, city):
            v["instance_id"] = c["instance_id"]
        for v in named:
            ident = self.by_source.get(v["source"])
            if ident is None:
                ident = self.by_source[v["source"]] = self.matching.next_id
                self.matching.next_id += 1
            v["instance_id"] = ident
        return vectors


class AV2Log:
    """One AV2 sensor log: calibration, poses, frames and their sample dicts (see the module
    docstring; the dict has the keys of the nuScenes loader's samples that the training,
    evaluation and bag code read)."""

    def __init__(self, log_dir, max_offset_ms: float = MAX_OFFSET_MS, load_images: bool = True):
        self.dir = Path(log_dir)
        self.log_id = self.dir.name
        self.load_images = load_images
        if not self.dir.is_dir():
            raise AV2FormatError(f"{self.dir}: not an AV2 log folder")
        calib = self.dir / "calibration"
        intr = read_feather(
            calib / "intrinsics.feather",
            ("sensor_name", "fx_px", "fy_px", "cx_px", "cy_px", "height_px", "width_px"),
        )
        ext = read_feather(calib / "egovehicle_SE3_sensor.feather", ("sensor_name",) + _POSE_COLUMNS)
        poses = read_feather(self.dir / "city_SE3_egovehicle.feather", ("timestamp_ns",) + _POSE_COLUMNS)
        names_i, names_e = list(intr["sensor_name"]), list(ext["sensor_name"])
        ext_T = _poses(ext, len(names_e))
        self.intrinsics, self.cam2ego, self.sizes = [], [], []
        for cam in AV2_CAM_NAMES:
            if cam not in names_i:
                raise AV2FormatError(f"{calib / 'intrinsics.feather'}: no camera {cam}")
            if cam not in names_e:
                raise AV2FormatError(f"{calib / 'egovehicle_SE3_sensor.feather'}: no camera {cam}")
            i, e = names_i.index(cam), names_e.index(cam)
            k = np.array(
                [[intr["fx_px"][i], 0, intr["cx_px"][i]], [0, intr["fy_px"][i], intr["cy_px"][i]], [0, 0, 1]]
            )
            self.intrinsics.append(k.astype(np.float64))
            self.cam2ego.append(ext_T[e])
            self.sizes.append((int(intr["width_px"][i]), int(intr["height_px"][i])))
        self.intrinsics, self.cam2ego = np.stack(self.intrinsics), np.stack(self.cam2ego)
        order = np.argsort(poses["timestamp_ns"])
        self.pose_stamps = poses["timestamp_ns"].astype(np.int64)[order]
        self.poses = _poses(poses, len(order))[order]
        if not len(self.pose_stamps):
            raise AV2FormatError(f"{self.dir / 'city_SE3_egovehicle.feather'}: no poses")
        maps = sorted((self.dir / "map").glob("log_map_archive_*.json"))
        if not maps:
            raise AV2FormatError(f"{self.dir / 'map'}: no log_map_archive_*.json")
        self.map = AV2Map.from_json(maps[0])
        self.frames = self._frames(max_offset_ms)

    def _stamps(self, cam: str) -> np.ndarray:
        folder = self.dir / "sensors" / "cameras" / cam
        stamps = sorted(int(p.stem) for p in folder.glob("*.jpg") if p.stem.isdigit())
        if not stamps:
            raise AV2FormatError(f"{folder}: no images")
        return np.asarray(stamps, np.int64)

    def _frames(self, max_offset_ms: float) -> list:
        """Per frame: the 7 image timestamps (ns), anchor first."""
        per_cam = [self._stamps(c) for c in AV2_CAM_NAMES]
        frames = []
        for t in per_cam[0]:
            picks = [t]
            for stamps in per_cam[1:]:
                j = int(np.argmin(np.abs(stamps - t)))
                if abs(int(stamps[j]) - int(t)) > max_offset_ms * 1e6:
                    break
                picks.append(int(stamps[j]))
            else:
                frames.append(picks)
        return frames

    def __len__(self) -> int:
        return len(self.frames)

    def ego2city(self, stamp_ns: int) -> np.ndarray:
        j = int(np.argmin(np.abs(self.pose_stamps - stamp_ns)))
        return self.poses[j]

    def ground_truth(self, i: int) -> dict:
        """Frame ``i`` without images (``images`` None)."""
        stamps = self.frames[i]
        ego2city = self.ego2city(stamps[0])
        paths = [
            str(self.dir / "sensors" / "cameras" / cam / f"{t}.jpg") for cam, t in zip(AV2_CAM_NAMES, stamps)
        ]
        return {
            "token": f"{self.log_id}-{stamps[0]}",
            "scene": self.log_id,
            "timestamp": int(stamps[0]) // 1000,  # microseconds, as nuScenes
            "cam_names": list(AV2_CAM_NAMES),
            "intrinsics": self.intrinsics.copy(),
            "cam2ego": self.cam2ego.copy(),
            "lidar2ego": np.eye(4),
            "ego2global": ego2city,
            "lidar2global": ego2city.copy(),
            "cam_timestamps": np.asarray(stamps, np.int64) // 1000,
            "cam_ego2global": np.stack([self.ego2city(t) for t in stamps]),
            "image_paths": paths,
            "vectors": self.map.vectors(ego2city),
            "images": None,
        }

    def __getitem__(self, i: int) -> dict:
        s = self.ground_truth(i)
        if self.load_images:
            s["images"] = [_read_image(p) for p in s["image_paths"]]
        return s


def _read_image(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise AV2FormatError(f"{path}: not a readable image")
    return img


def find_logs(root) -> list[Path]:
    """The log folders under ``root`` (a split folder, or one log)."""
    root = Path(root)
    if (root / "calibration").is_dir():
        return [root]
    logs = sorted(p for p in root.iterdir() if (p / "calibration").is_dir()) if root.is_dir() else []
    if not logs:
        raise AV2FormatError(f"{root}: no AV2 logs (folders with calibration/)")
    return logs
