"""A tiny nuScenes-format dataset for tests: ``make_nuscenes_fixture(root) -> dict``.

Writes ``root/v1.0-mini/*.json`` (the 13 tables ``nuscenes.NuScenes`` loads), a map expansion
``root/maps/expansion/singapore-onenorth.json`` (``NuScenesMap`` layers incl. arcline paths and
connectivity), a map mask PNG, small dummy JPEGs for the six cameras and a ``LIDAR_TOP`` point
file per key frame. Two scenes with the names of real mini-split scenes, so split selection
works: ``scene-0061`` (mini_train, 3 samples) and ``scene-0103`` (mini_val, 2 samples).

The map, in global metres (all on the ``singapore-onenorth`` map):

* main road x in [494, 506] along y in [400, 600]; lane N (northbound, centre x = 503, y 450 ->
  505), straight connector CS (x = 503, y 505 -> 515), lane N2 (y 515 -> 600), right-turn
  connector CR (quarter circle radius 10 about (513, 505): (503, 505) -> (513, 515)), lane E
  (eastbound, y = 515, x 513 -> 560), lane S (southbound, x = 497, y 600 -> 400);
* side road x in [506, 560], y in [511, 519];
* lane divider x = 500 (y 400 -> 600), road divider y = 517 (x 506 -> 560);
* ped crossings [494, 506] x [522, 526] and [494, 506] x [527, 533];
* lane N's record lists its left divider (x = 500) as painted segments (``DOUBLE_DASHED_WHITE``),
  lane S's record lists its left one as unpainted (``NIL``); the other lanes list none;
* connectivity N -> CS -> N2 and N -> CR -> E; a drivable_area of the two road rectangles.

Sample 0 of scene-0061 has its LiDAR exactly at (500, 500) with the LiDAR x axis along global +x
(ego heading north, LiDAR yaw -90 deg in the ego frame), so its local map frame is the global
frame shifted by (-500, -500): the hand-computed vectors in ``info["expected_sample0"]``.
Sample 0 of scene-0103 is far from every map element (no GT).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.vocabulary import CAM_NAMES

VERSION = "v1.0-mini"
LOCATION = "singapore-onenorth"
LIDAR_TRANSLATION = (0.943713, 0.0, 1.84023)
SPEED = 5.0  # m/s along the heading, for per-camera ego poses
# camera capture offsets (microseconds) relative to the LiDAR sweep, like the rolling nuScenes rig
CAM_DT_US = {
    "CAM_FRONT": 12000,
    "CAM_FRONT_RIGHT": 20000,
    "CAM_FRONT_LEFT": 4000,
    "CAM_BACK": 37000,
    "CAM_BACK_LEFT": 29000,
    "CAM_BACK_RIGHT": 45000,
}


def _tok(*parts) -> str:
    return hashlib.md5("/".join(map(str, parts)).encode()).hexdigest()


def _quat_yaw(yaw_rad: float) -> list:
    return [math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]


def _quat_from_matrix(R: np.ndarray) -> list:
    from pyquaternion import Quaternion

    q = Quaternion(matrix=R, atol=1e-6)
    return [float(v) for v in q.elements]


class _MapBuilder:
    """Accumulates the map-expansion layers."""

    def __init__(self):
        self.layers = {
            k: []
            for k in (
                "polygon",
                "line",
                "node",
                "drivable_area",
                "road_segment",
                "road_block",
                "lane",
                "ped_crossing",
                "walkway",
                "stop_line",
                "carpark_area",
                "road_divider",
                "lane_divider",
                "traffic_light",
                "lane_connector",
            )
        }
        self.arcline_path_3: dict = {}
        self.connectivity: dict = {}

    def _nodes(self, pts) -> list:
        toks = []
        for x, y in pts:
            t = _tok("node", len(self.layers["node"]))
            self.layers["node"].append({"token": t, "x": float(x), "y": float(y)})
            toks.append(t)
        return toks

    def polygon(self, pts, holes=()) -> str:
        t = _tok("polygon", len(self.layers["polygon"]))
        self.layers["polygon"].append(
            {
                "token": t,
                "exterior_node_tokens": self._nodes(pts),
                "holes": [{"node_tokens": self._nodes(h)} for h in holes],
            }
        )
        return t

    def line(self, pts) -> str:
        t = _tok("line", len(self.layers["line"]))
        self.layers["line"].append({"token": t, "node_tokens": self._nodes(pts)})
        return t

    def box(self, x0, y0, x1, y1) -> str:
        return self.polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])

    def road_segment(self, name, rect, drivable) -> str:
        t = _tok("road_segment", name)
        self.layers["road_segment"].append(
            {
                "token": t,
                "polygon_token": self.box(*rect),
                "is_intersection": False,
                "drivable_area_token": drivable,
            }
        )
        return t

    def lane(self, name, rect, paths, layer="lane") -> str:
        t = _tok(layer, name)
        rec = {"token": t, "polygon_token": self.box(*rect)}
        if layer == "lane":
            rec.update(
                lane_type="CAR",
                from_edge_line_token=None,
                to_edge_line_token=None,
                left_lane_divider_segments=[],
                right_lane_divider_segments=[],
            )
        self.layers[layer].append(rec)
        self.arcline_path_3[t] = paths
        self.connectivity[t] = {"incoming": [], "outgoing": []}
        return t

    def divider_segments(self, lane: str, side: str, pts, segment_type: str) -> None:
        """The lane record's ``<side>_lane_divider_segments``: nodes at ``pts``, one paint type."""
        rec = next(r for r in self.layers["lane"] if r["token"] == lane)
        rec[f"{side}_lane_divider_segments"] = [
            {"node_token": t, "segment_type": segment_type} for t in self._nodes(pts)
        ]

    def link(self, a: str, b: str) -> None:
        self.connectivity[a]["outgoing"].append(b)
        self.connectivity[b]["incoming"].append(a)

    def json(self) -> dict:
        doc = dict(self.layers)
        doc.update(
            version="1.3",
            canvas_edge=[1000.0, 1000.0],
            arcline_path_3=self.arcline_path_3,
            connectivity=self.connectivity,
        )
        return doc


def _straight(x, y, yaw_deg, length) -> dict:
    return {
        "start_pose": [float(x), float(y), math.radians(yaw_deg)],
        "end_pose": [
            float(x + length * math.cos(math.radians(yaw_deg))),
            float(y + length * math.sin(math.radians(yaw_deg))),
            math.radians(yaw_deg),
        ],
        "shape": "LSL",
        "radius": 999.999,
        "segment_length": [0.0, float(length), 0.0],
    }


def _right_quarter(x, y, yaw_deg, radius) -> dict:
    end_yaw = yaw_deg - 90.0
    return {
        "start_pose": [float(x), float(y), math.radians(yaw_deg)],
        "end_pose": [float(x + radius), float(y + radius), math.radians(end_yaw)],
        "shape": "RSR",
        "radius": float(radius),
        "segment_length": [float(radius * math.pi / 2), 0.0, 0.0],
    }


def build_map() -> dict:
    """The map expansion JSON (layers as documented in the module docstring)."""
    m = _MapBuilder()
    da = _tok("drivable_area", 0)
    m.layers["drivable_area"].append(
        {"token": da, "polygon_tokens": [m.box(494, 400, 506, 600), m.box(506, 511, 560, 519)]}
    )
    m.road_segment("main", (494, 400, 506, 600), da)
    m.road_segment("side", (506, 511, 560, 519), da)
    n = m.lane("N", (500, 450, 506, 505), [_straight(503, 450, 90, 55)])
    n2 = m.lane("N2", (500, 515, 506, 600), [_straight(503, 515, 90, 85)])
    m.lane("S", (494, 400, 500, 600), [_straight(497, 600, -90, 200)])
    e = m.lane("E", (513, 511, 560, 519), [_straight(513, 515, 0, 47)])
    cs = m.lane("CS", (500, 505, 506, 515), [_straight(503, 505, 90, 10)], layer="lane_connector")
    cr = m.lane("CR", (500, 505, 513, 519), [_right_quarter(503, 505, 90, 10)], layer="lane_connector")
    m.link(n, cs), m.link(cs, n2), m.link(n, cr), m.link(cr, e)
    m.layers["lane_divider"].append(
        {
            "token": _tok("lane_divider", 0),
            "line_token": m.line([(500, 400), (500, 600)]),
            "lane_divider_segments": [],
        }
    )
    m.layers["road_divider"].append(
        {
            "token": _tok("road_divider", 0),
            "line_token": m.line([(506, 517), (560, 517)]),
            "road_segment_token": _tok("road_segment", "side"),
        }
    )
    for i, (y0, y1) in enumerate(((522, 526), (527, 533))):
        m.layers["ped_crossing"].append(
            {
                "token": _tok("ped_crossing", i),
                "polygon_token": m.box(494, y0, 506, y1),
                "road_segment_token": _tok("road_segment", "main"),
            }
        )
    # the lane records' own divider segments (added last: the other records' tokens stay as they were)
    m.divider_segments(n, "left", [(500, 450), (500, 505)], "DOUBLE_DASHED_WHITE")
    m.divider_segments(_tok("lane", "S"), "left", [(500, 600), (500, 400)], "NIL")
    return m.json()


LANE_LAYERS = {
    "N": "lane",
    "N2": "lane",
    "S": "lane",
    "E": "lane",
    "CS": "lane_connector",
    "CR": "lane_connector",
}
"""The fixture's lanes and lane connectors by name -> their map layer."""


def lane_tokens() -> dict:
    """Lane / lane connector name -> record token."""
    return {name: _tok(layer, name) for name, layer in LANE_LAYERS.items()}


def expected_sample0() -> list:
    """Hand-computed GT of scene-0061 sample 0 (LiDAR at (500, 500), local = global - (500, 500)).

    (cls, pts) with raw vertices; the centerline turn through the quarter circle is checked
    separately (its simplified arc vertices come from the 0.5 m discretisation), so it is given
    here only by its straight start, its end and the circle.
    """
    return [
        (0, [[0.0, -30.0], [0.0, 30.0]]),  # lane divider
        (0, [[6.0, 17.0], [15.0, 17.0]]),  # road divider
        (1, [[-6.0, 26.0], [6.0, 26.0], [6.0, 22.0], [-6.0, 22.0], [-6.0, 26.0]]),  # crossing, CW
        (1, [[-6.0, 30.0], [6.0, 30.0], [6.0, 27.0], [-6.0, 27.0], [-6.0, 30.0]]),  # cut at y = 30
        (2, [[-6.0, -29.8], [-6.0, 29.8]]),  # left curb, CW = upwards
        (2, [[6.0, 29.8], [6.0, 19.0], [14.8, 19.0]]),  # right curb, above the side road
        (2, [[14.8, 11.0], [6.0, 11.0], [6.0, -29.8]]),  # right curb, below it
        (3, [[3.0, -30.0], [3.0, 30.0]]),  # N -> CS -> N2
        (3, "turn"),  # N -> CR -> E: (3,-30) (3,5) arc (13,15) (15,15)
        (3, [[-3.0, 30.0], [-3.0, -30.0]]),  # S
    ]


def _ego_pose(x, y, heading_deg):
    """Ego translation so that the LiDAR (at LIDAR_TRANSLATION in the ego frame) is at (x, y)."""
    h = math.radians(heading_deg)
    lx, ly = LIDAR_TRANSLATION[0], LIDAR_TRANSLATION[1]
    ex = x - (math.cos(h) * lx - math.sin(h) * ly)
    ey = y - (math.sin(h) * lx + math.cos(h) * ly)
    return ex, ey


# scene name -> list of (LiDAR x, LiDAR y, ego heading deg)
SCENES = {
    "scene-0061": [(500.0, 500.0, 90.0), (502.0, 506.0, 115.0), (501.0, 520.0, 60.0)],
    "scene-0103": [(900.0, 900.0, 0.0), (530.0, 515.0, 0.0)],
}


def make_nuscenes_fixture(root: Path, image_scale: float = 0.1, sweeps_per_sample: int = 0) -> dict:
    """Write the dataset under ``root``; images are 1600x900 * image_scale with matching intrinsics.

    ``sweeps_per_sample``: non-key-frame sample_data (``sweeps/``) per channel between two key
    frames, poses and times interpolated (their ``sample_token`` is the next key frame's).

    Returns dict(version, dataroot, location, scene_names, sample_tokens {scene: [tokens]},
    lidar_poses {token: (x, y, ego heading deg)}, cam_names, image_size (w, h), expected_sample0,
    lane_tokens {lane name: token}).
    """
    root = Path(root)
    tables = {
        k: []
        for k in (
            "category",
            "attribute",
            "visibility",
            "instance",
            "sensor",
            "calibrated_sensor",
            "ego_pose",
            "log",
            "scene",
            "sample",
            "sample_data",
            "sample_annotation",
            "map",
        )
    }
    rig = nuscenes_rig()
    w, h = int(round(1600 * image_scale)), int(round(900 * image_scale))
    channels = list(CAM_NAMES) + ["LIDAR_TOP"]
    calib_tok = {}
    for ci, ch in enumerate(channels):
        sensor_tok = _tok("sensor", ch)
        tables["sensor"].append(
            {"token": sensor_tok, "channel": ch, "modality": "lidar" if ch == "LIDAR_TOP" else "camera"}
        )
        calib_tok[ch] = _tok("calibrated_sensor", ch)
        if ch == "LIDAR_TOP":
            rec = {
                "translation": list(LIDAR_TRANSLATION),
                "rotation": _quat_yaw(-math.pi / 2),
                "camera_intrinsic": [],
            }
        else:
            K = rig.intrinsics[ci].copy()
            K[:2] *= image_scale
            T = rig.cam2ego[ci]
            rec = {
                "translation": T[:3, 3].tolist(),
                "rotation": _quat_from_matrix(T[:3, :3]),
                "camera_intrinsic": K.tolist(),
            }
        tables["calibrated_sensor"].append({"token": calib_tok[ch], "sensor_token": sensor_tok, **rec})

    log_tok = _tok("log", 0)
    tables["log"].append(
        {
            "token": log_tok,
            "logfile": "fixture-log",
            "vehicle": "n015",
            "date_captured": "2018-07-24",
            "location": LOCATION,
        }
    )
    tables["map"].append(
        {
            "token": _tok("map", 0),
            "log_tokens": [log_tok],
            "category": "semantic_prior",
            "filename": f"maps/{_tok('map', 0)}.png",
        }
    )
    (root / "maps" / "expansion").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(root / tables["map"][0]["filename"]), np.zeros((10, 10), np.uint8))
    with open(root / "maps" / "expansion" / f"{LOCATION}.json", "w") as fh:
        json.dump(build_map(), fh)

    sample_tokens, lidar_poses = {}, {}
    t0 = 1532402927000000
    colours = np.linspace(40, 220, len(CAM_NAMES)).astype(np.uint8)

    def sensor_record(scene, ch, sd_tok, sample_tok, pose, ts, key):
        """One sample_data (+ its ego pose and file) of channel ``ch``; LiDAR at ``pose``, time ts."""
        x, y, heading = pose
        dt = CAM_DT_US.get(ch, 0)
        hr = math.radians(heading)
        ex, ey = _ego_pose(x, y, heading)
        ex, ey = ex + SPEED * dt * 1e-6 * math.cos(hr), ey + SPEED * dt * 1e-6 * math.sin(hr)
        pose_tok = _tok("ego_pose", sd_tok)
        tables["ego_pose"].append(
            {"token": pose_tok, "timestamp": ts + dt, "rotation": _quat_yaw(hr), "translation": [ex, ey, 0.0]}
        )
        folder = "samples" if key else "sweeps"
        if ch == "LIDAR_TOP":
            fname = f"{folder}/LIDAR_TOP/{scene}__LIDAR_TOP__{ts}.pcd.bin"
            pts = np.zeros((16, 5), np.float32)
            pts[:, 0], pts[:, 1], pts[:, 2] = np.linspace(-5, 5, 16), 8.0, -1.8
            (root / folder / "LIDAR_TOP").mkdir(parents=True, exist_ok=True)
            pts.tofile(root / fname)
            fmt, sw, sh = "pcd", 0, 0
        else:
            fname = f"{folder}/{ch}/{scene}__{ch}__{ts + dt}.jpg"
            (root / folder / ch).mkdir(parents=True, exist_ok=True)
            img = np.full((h, w, 3), colours[CAM_NAMES.index(ch)], np.uint8)
            img[:, : max(1, w // 10)] = (0, 0, 255)  # a red left edge: orientation check
            cv2.imwrite(str(root / fname), img)
            fmt, sw, sh = "jpg", w, h
        return {
            "token": sd_tok,
            "sample_token": sample_tok,
            "ego_pose_token": pose_tok,
            "calibrated_sensor_token": calib_tok[ch],
            "timestamp": ts + dt,
            "fileformat": fmt,
            "is_key_frame": key,
            "height": sh,
            "width": sw,
            "filename": fname,
            "prev": "",
            "next": "",
        }

    for si, (scene, poses) in enumerate(SCENES.items()):
        scene_tok = _tok("scene", scene)
        toks = [_tok("sample", scene, i) for i in range(len(poses))]
        sample_tokens[scene] = toks
        tables["scene"].append(
            {
                "token": scene_tok,
                "log_token": log_tok,
                "nbr_samples": len(poses),
                "first_sample_token": toks[0],
                "last_sample_token": toks[-1],
                "name": scene,
                "description": "maptr_ros test fixture",
            }
        )
        stamps = [t0 + si * 100_000_000 + i * 500_000 for i in range(len(poses))]
        for i, pose in enumerate(poses):
            lidar_poses[toks[i]] = pose
            tables["sample"].append(
                {
                    "token": toks[i],
                    "timestamp": stamps[i],
                    "scene_token": scene_tok,
                    "prev": toks[i - 1] if i else "",
                    "next": toks[i + 1] if i + 1 < len(poses) else "",
                }
            )
        for ch in channels:
            chain = []
            for i, pose in enumerate(poses):
                chain.append(
                    sensor_record(
                        scene, ch, _tok("sample_data", scene, i, ch), toks[i], pose, stamps[i], True
                    )
                )
                if i + 1 == len(poses):
                    break
                for k in range(1, sweeps_per_sample + 1):  # sweeps: poses and times in between
                    f = k / (sweeps_per_sample + 1)
                    mid = tuple(a + f * (b - a) for a, b in zip(pose, poses[i + 1]))
                    ts = int(stamps[i] + f * (stamps[i + 1] - stamps[i]))
                    chain.append(
                        sensor_record(
                            scene,
                            ch,
                            _tok("sample_data", scene, i, ch, "sweep", k),
                            toks[i + 1],
                            mid,
                            ts,
                            False,
                        )
                    )
            for a_rec, b_rec in zip(chain[:-1], chain[1:]):
                a_rec["next"], b_rec["prev"] = b_rec["token"], a_rec["token"]
            tables["sample_data"].extend(chain)
    (root / VERSION).mkdir(parents=True, exist_ok=True)
    for name, rows in tables.items():
        with open(root / VERSION / f"{name}.json", "w") as fh:
            json.dump(rows, fh)
    return {
        "version": VERSION,
        "dataroot": str(root),
        "location": LOCATION,
        "scene_names": list(SCENES),
        "sample_tokens": sample_tokens,
        "lidar_poses": lidar_poses,
        "cam_names": list(CAM_NAMES),
        "image_size": (w, h),
        "expected_sample0": expected_sample0(),
        "lane_tokens": lane_tokens(),
    }
