"""nuScenes samples and their map ground truth, through ``nuscenes-devkit``.

    from maptr_ros.data.nuscenes import NuScenesSamples
    ds = NuScenesSamples("/data/nuscenes", "v1.0-trainval", split="val")
    s = ds[0]                      # a DESIGN.md sample dict (+ per-camera extras, see below)
    ds.write_gt_json("nuscenes_map_anns_val.json", class_names)   # the official GT file

The map GT follows the official converter (``maptr_ros.data.map_gt``): the patch of each sample
is centred on its LiDAR (lidar2global = ego2global @ lidar2ego of the LIDAR_TOP key frame), map
records come from ``NuScenesMap`` in the official order (road then lane dividers; ped
crossings; road segments, lanes; lane connectors then lanes with 0.5 m ``discretize_lanes`` and
the connectivity graph). Records are preselected with an STR tree on their bounds (the
official code intersects every record of the map; the result is the same, only faster).
The lane ground truth of a sample (lanes, lane connectors, lane graph and drivable area, the
``/map/gt_lanes`` / ``/map/gt_drivable`` of the converted bags) comes from the same records
(:mod:`maptr_ros.lanes.nuscenes_gt`).

Each sample dict holds the DESIGN.md keys (``token``, ``scene``, ``timestamp``, ``cam_names``,
``images``, ``intrinsics``, ``cam2ego``, ``lidar2ego``, ``ego2global``, ``vectors``) and, because
nuScenes cameras fire at different times than the LiDAR:
``cam_tokens`` (N sample_data tokens), ``cam_timestamps`` (N,) int64 microseconds,
``cam_ego2global`` (N,4,4) ego pose at each image, ``cam2lidar`` (N,4,4) camera -> LiDAR of the
key frame through the two ego poses (the official ``sensor2lidar``), ``image_paths`` (N),
``lidar_token``, ``lidar_path``, ``lidar2global`` (4,4), ``location``, ``scene_token``,
``prev`` / ``next`` sample tokens.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence

import numpy as np

from ..geometry import transform_from_quat_wxyz
from ..vocabulary import CAM_NAMES, CLASS_NAMES
from . import map_gt

LINE_LAYERS = ("road_divider", "lane_divider")
CENTERLINE_LAYERS = ("lane_connector", "lane")
DISCRETIZE_RESOLUTION = 0.5
SPLITS = ("train", "val", "test", "all")


def _pose_matrix(rotation, translation) -> np.ndarray:
    """4x4 from a nuScenes (w, x, y, z) quaternion and a translation."""
    return transform_from_quat_wxyz(translation, rotation)


def _bad_table(table_root: str) -> str | None:
    """The first table file of ``table_root`` that is not readable JSON, with the reason."""
    for name in sorted(os.listdir(table_root)):
        path = os.path.join(table_root, name)
        if not name.endswith(".json") or not os.path.isfile(path):
            continue
        try:
            with open(path) as f:
                json.load(f)
        except (OSError, ValueError) as exc:
            what = "empty" if os.path.getsize(path) == 0 else "truncated or not JSON"
            return f"{path}: {what} ({exc})"
    return None


def load_tables(dataroot: str, version: str, verbose: bool = False):
    """``NuScenes(version, dataroot)``; a missing folder or a broken table raises ValueError naming it."""
    from nuscenes.nuscenes import NuScenes

    table_root = os.path.join(dataroot, version)
    if not os.path.isdir(table_root):
        raise ValueError(f"{table_root}: no nuScenes tables for version {version!r} here")
    try:
        return NuScenes(version=version, dataroot=dataroot, verbose=verbose)
    except Exception as exc:
        bad = _bad_table(table_root)
        if bad is not None:
            raise ValueError(bad) from None
        raise ValueError(f"{table_root}: unreadable nuScenes tables ({type(exc).__name__}: {exc})") from exc


def official_patch(lidar2global: np.ndarray) -> map_gt.Patch:
    """The patch exactly as the official converter computes its angle (through a quaternion and
    ``quaternion_yaw``, in degrees as ``yaw / pi * 180``)."""
    from nuscenes.eval.common.utils import quaternion_yaw
    from pyquaternion import Quaternion

    T = np.asarray(lidar2global, dtype=np.float64)
    angle = quaternion_yaw(Quaternion(matrix=T)) / np.pi * 180
    return map_gt.Patch(float(T[0, 3]), float(T[1, 3]), float(angle))


class _LayerIndex:
    """Shapely geometries of one map layer (record order) with an STR tree over them."""

    def __init__(self, records: list, geoms: list):
        import shapely

        self.records = records
        self.geoms = np.array(geoms, dtype=object)
        self.tree = shapely.STRtree(self.geoms) if len(geoms) else None

    def query(self, patch_polygon) -> list[int]:
        """Indices (ascending = record order) of geometries whose bounds meet the patch."""
        if self.tree is None:
            return []
        return sorted(int(i) for i in self.tree.query(patch_polygon))


class NuScenesMapGT:
    """Vector map GT of one nuScenes map (``NuScenesMap`` of ``location``)."""

    def __init__(self, dataroot: str, location: str):
        from nuscenes.map_expansion.map_api import NuScenesMap

        try:
            self.map = NuScenesMap(dataroot=dataroot, map_name=location)
        except FileNotFoundError as e:
            raise ValueError(
                f"{dataroot}: no map expansion for {location!r} ({e.filename}); "
                "download the nuScenes map expansion into maps/expansion/"
            ) from None
        except ValueError as e:  # json.JSONDecodeError: a truncated or empty map file
            path = os.path.join(dataroot, "maps", "expansion", f"{location}.json")
            raise ValueError(f"{path}: truncated or not JSON ({e})") from None
        self._lines = {name: self._line_index(name) for name in LINE_LAYERS}
        self._polys = {name: self._polygon_index(name) for name in ("ped_crossing", "road_segment", "lane")}
        self._center = {"lane_connector": self._polygon_index("lane_connector"), "lane": self._polys["lane"]}
        self._discrete: dict[str, np.ndarray] = {}

    def _line_index(self, layer: str) -> _LayerIndex:
        from shapely.geometry import LineString

        recs, geoms = [], []
        for rec in getattr(self.map, layer):
            line = self.map.extract_line(rec["line_token"])
            if line.is_empty:  # lines without nodes are skipped, as officially
                continue
            recs.append(rec)
            geoms.append(line if isinstance(line, LineString) else LineString(line))
        return _LayerIndex(recs, geoms)

    def _polygon_index(self, layer: str) -> _LayerIndex:
        recs, geoms = [], []
        for rec in getattr(self.map, layer):
            if rec.get("polygon_token") is None:
                continue
            recs.append(rec)
            geoms.append(self.map.extract_polygon(rec["polygon_token"]))
        return _LayerIndex(recs, geoms)

    def _centerline(self, token: str) -> np.ndarray:
        if token not in self._discrete:
            pts = self.map.discretize_lanes([token], DISCRETIZE_RESOLUTION)[token]
            self._discrete[token] = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        return self._discrete[token]

    def _links(self, token: str) -> tuple[list, list]:
        """(incoming, outgoing) lane tokens of a lane / lane connector (``NuScenesMap``'s
        connectivity; none for a token the graph does not know)."""
        try:
            return list(self.map.get_incoming_lane_ids(token)), list(self.map.get_outgoing_lane_ids(token))
        except ValueError:  # not in the connectivity graph
            return [], []

    def lane_records(self, patch_polygon) -> list[tuple[str, dict, map_gt.LaneRecord]]:
        """(layer, map record, :class:`~maptr_ros.data.map_gt.LaneRecord`) of every lane connector
        then lane whose polygon's bounds meet ``patch_polygon`` (global), record order."""
        out = []
        for layer in CENTERLINE_LAYERS:
            idx = self._center[layer]
            for i in idx.query(patch_polygon):
                rec = idx.records[i]
                tok = rec["token"]
                incoming, outgoing = self._links(tok)
                lane = map_gt.LaneRecord(
                    tok, self._centerline(tok), polygon=idx.geoms[i], incoming=incoming, outgoing=outgoing
                )
                out.append((layer, rec, lane))
        return out

    def _lane_records(self, patch_polygon) -> list:
        return [lane for _, _, lane in self.lane_records(patch_polygon)]

    def divider_lines(self, patch_polygon) -> list:
        """Road then lane divider lines (global shapely) whose bounds meet ``patch_polygon``."""
        return [
            self._lines[name].geoms[i] for name in LINE_LAYERS for i in self._lines[name].query(patch_polygon)
        ]

    def surface_polygons(self, patch_polygon) -> tuple[list, list]:
        """(road segment polygons, lane polygons) whose bounds meet ``patch_polygon`` (global): the
        road surface of the boundary GT."""
        return tuple(
            [self._polys[name].geoms[i] for i in self._polys[name].query(patch_polygon)]
            for name in ("road_segment", "lane")
        )

    def vectors(
        self, lidar2global: np.ndarray, class_ids: Sequence[int] = map_gt.ALL_CLASS_IDS
    ) -> list[dict]:
        """Sample ``vectors`` around a LiDAR pose (lidar2global (4,4))."""
        patch = official_patch(lidar2global)
        poly = patch.polygon

        def pick(index: _LayerIndex):
            return [index.geoms[i] for i in index.query(poly)]

        dividers = [g for name in LINE_LAYERS for g in pick(self._lines[name])]
        return map_gt.vectorize_local_map(
            patch,
            dividers=dividers,
            ped_crossings=pick(self._polys["ped_crossing"]),
            road_polygons=pick(self._polys["road_segment"]),
            lane_polygons=pick(self._polys["lane"]),
            lanes=self._lane_records(poly) if map_gt.CENTERLINE in class_ids else [],
            class_ids=class_ids,
        )


def split_scene_names(version: str, split: str) -> list[str] | None:
    """Scene names of a split (None = every scene): train/val of trainval or mini, test."""
    from nuscenes.utils import splits

    if split == "all":
        return None
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    if version.endswith("mini"):
        table = {"train": splits.mini_train, "val": splits.mini_val}
    elif version.endswith("test"):
        table = {"test": splits.test}
    else:
        table = {"train": splits.train, "val": splits.val}
    if split not in table:
        raise ValueError(f"split {split!r} does not exist for {version}")
    return list(table[split])


class NuScenesSamples(Sequence):
    """nuScenes key frames as DESIGN.md sample dicts (official ``nusc.sample`` order).

    ``split``: "train" / "val" (of trainval or mini by ``version``), "test", "all";
    ``scenes``: explicit scene names instead; ``load_images``: read the six JPEGs (else
    ``images`` is None); ``class_ids``: GT classes to extract (default all four).
    """

    def __init__(
        self,
        dataroot: str,
        version: str = "v1.0-trainval",
        split: str = "all",
        scenes: Iterable[str] | None = None,
        load_images: bool = True,
        class_ids: Sequence[int] = map_gt.ALL_CLASS_IDS,
        nusc=None,
        verbose: bool = False,
    ):
        if nusc is None:
            nusc = load_tables(dataroot, version, verbose)
        self.nusc = nusc
        self.dataroot = dataroot
        self.version = version
        self.load_images = load_images
        self.class_ids = tuple(class_ids)
        names = list(scenes) if scenes is not None else split_scene_names(version, split)
        if names is None:
            scene_tokens = {s["token"] for s in nusc.scene}
        else:
            by_name = {s["name"]: s["token"] for s in nusc.scene}
            scene_tokens = {by_name[n] for n in names if n in by_name}
        self.tokens = [s["token"] for s in nusc.sample if s["scene_token"] in scene_tokens]
        self._maps: dict[str, NuScenesMapGT] = {}

    def __len__(self) -> int:
        return len(self.tokens)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        return self.sample(self.tokens[i])

    def map_gt(self, location: str) -> NuScenesMapGT:
        if location not in self._maps:
            self._maps[location] = NuScenesMapGT(self.dataroot, location)
        return self._maps[location]

    def _sensor(self, sd_token: str):
        sd = self.nusc.get("sample_data", sd_token)
        cs = self.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        pose = self.nusc.get("ego_pose", sd["ego_pose_token"])
        return (
            sd,
            cs,
            _pose_matrix(cs["rotation"], cs["translation"]),
            _pose_matrix(pose["rotation"], pose["translation"]),
        )

    def calibration(self, token: str) -> dict:
        """Everything but images and GT of a sample (see the module docstring for the keys)."""
        nusc = self.nusc
        rec = nusc.get("sample", token)
        scene = nusc.get("scene", rec["scene_token"])
        location = nusc.get("log", scene["log_token"])["location"]
        lidar_sd, _, lidar2ego, ego2global = self._sensor(rec["data"]["LIDAR_TOP"])
        global2lidar = np.linalg.inv(ego2global @ lidar2ego)
        intr, cam2ego, cam_e2g, cam2lidar, toks, stamps, paths = [], [], [], [], [], [], []
        for cam in CAM_NAMES:
            if cam not in rec["data"]:
                raise ValueError(f"{self.dataroot}: sample {token} has no {cam} image")
            sd, cs, c2e, e2g = self._sensor(rec["data"][cam])
            intr.append(np.asarray(cs["camera_intrinsic"], dtype=np.float64))
            cam2ego.append(c2e)
            cam_e2g.append(e2g)
            cam2lidar.append(global2lidar @ e2g @ c2e)
            toks.append(sd["token"])
            stamps.append(int(sd["timestamp"]))
            paths.append(os.path.join(self.dataroot, sd["filename"]))
        return {
            "token": token,
            "scene": scene["name"],
            "scene_token": scene["token"],
            "location": location,
            "timestamp": int(rec["timestamp"]),
            "prev": rec["prev"],
            "next": rec["next"],
            "cam_names": list(CAM_NAMES),
            "intrinsics": np.stack(intr),
            "cam2ego": np.stack(cam2ego),
            "lidar2ego": lidar2ego,
            "ego2global": ego2global,
            "lidar2global": ego2global @ lidar2ego,
            "cam_tokens": toks,
            "cam_timestamps": np.asarray(stamps, dtype=np.int64),
            "cam_ego2global": np.stack(cam_e2g),
            "cam2lidar": np.stack(cam2lidar),
            "image_paths": paths,
            "lidar_token": lidar_sd["token"],
            "lidar_path": os.path.join(self.dataroot, lidar_sd["filename"]),
        }

    def vectors(self, token: str) -> list[dict]:
        """GT vectors of a sample (official rules, LiDAR-yaw frame)."""
        return self._with_vectors(token)["vectors"]

    def sample(self, token: str) -> dict:
        """The full sample dict of one sample token."""
        s = self._with_vectors(token)
        s["images"] = [_read_image(p) for p in s["image_paths"]] if self.load_images else None
        return s

    def ground_truth(self, i: int) -> dict:
        """Sample ``i`` without reading its images (``images`` is None), like the synthetic dataset's."""
        s = self._with_vectors(self.tokens[i])
        s["images"] = None
        return s

    def _with_vectors(self, token: str) -> dict:
        s = self.calibration(token)
        s["vectors"] = self.map_gt(s["location"]).vectors(s["lidar2global"], self.class_ids)
        return s

    def write_gt_json(
        self, path: str, class_names: Sequence[str] = CLASS_NAMES[:3], progress: bool = True
    ) -> None:
        """The official GT JSON of these samples (classes beyond ``class_names`` left out)."""
        from tqdm import tqdm

        from ..eval.formats import write_gt_json

        n = len(class_names)
        items = (
            (tok, [v for v in self.vectors(tok) if v["cls"] < n])
            for tok in tqdm(self.tokens, desc="map GT", unit="sample", disable=not progress)
        )
        write_gt_json(path, items, class_names)

    def write_calibration_json(self, path: str, progress: bool = True) -> None:
        """Per-sample calibration (intrinsics, cam2ego, lidar2ego, poses, image paths) as JSON."""
        from tqdm import tqdm

        out = []
        for tok in tqdm(self.tokens, desc="calibration", unit="sample", disable=not progress):
            c = self.calibration(tok)
            out.append({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in c.items()})
        with open(path, "w") as fh:
            json.dump({"version": self.version, "samples": out}, fh)


def _read_image(path: str) -> np.ndarray:
    import cv2

    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot read the image (missing or not an image)")
    return img
