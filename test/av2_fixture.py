"""A small Argoverse 2 format log written by the tests: 7 ring cameras, calibration, poses and a
vector map of a straight two-lane road that climbs at 5 % (so the GT has height), with a painted
centre divider (shared by both lanes), a drivable area and a ped crossing.

    build_av2_log(root, log_id="log0", frames=3) -> Path of the log folder

The road runs along city +x; the ego drives along it at ``x = 2 m * frame``, its z on the road
surface, yaw 0 (a flat ego frame: the road then rises ``0.05 * x`` in the ego frame too).
Images are small (the front camera portrait 155 x 204, the others 204 x 155; intrinsics match).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from maptr_ros.geometry import matrix_to_quat_xyzw
from maptr_ros.vocabulary import AV2_CAM_NAMES

SLOPE = 0.05
FRAME_STEP_M = 2.0
FRAME_PERIOD_NS = 50_000_000  # 20 Hz cameras
T0_NS = 315_966_070_000_000_000
CAM_YAWS_DEG = (0, -45, 45, -150, 150, -90, 90)  # front center, front right, front left, ...
LANE_HALF = 3.5
ROAD_HALF = 5.0


def _cam2ego(yaw_deg: float) -> np.ndarray:
    """Optical frame (x right, y down, z forward) looking along ego yaw ``yaw_deg``, 1.6 m up."""
    a = math.radians(yaw_deg)
    fwd = np.array([math.cos(a), math.sin(a), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, fwd)
    m = np.eye(4)
    m[:3, :3] = np.stack([right, down, fwd], 1)
    m[:3, 3] = [1.2 * math.cos(a), 1.2 * math.sin(a), 1.6]
    return m


def _pose_columns(mats):
    q = np.array([matrix_to_quat_xyzw(m[:3, :3]) for m in mats])  # x, y, z, w
    t = np.array([m[:3, 3] for m in mats])
    return {
        "qw": q[:, 3],
        "qx": q[:, 0],
        "qy": q[:, 1],
        "qz": q[:, 2],
        "tx_m": t[:, 0],
        "ty_m": t[:, 1],
        "tz_m": t[:, 2],
    }


def map_points(xy):
    """Map-archive points {x, y, z} on the climbing road (z = SLOPE * x)."""
    return [{"x": float(x), "y": float(y), "z": SLOPE * float(x)} for x, y in xy]


def road_map() -> dict:
    xs = np.linspace(-100, 100, 41)
    centre = map_points([(x, 0.0) for x in xs])
    lanes = {
        "1": {  # right lane (y < 0), driving +x: left boundary = the centre line
            "id": 1,
            "left_lane_boundary": centre,
            "left_lane_mark_type": "DASHED_WHITE",
            "right_lane_boundary": map_points([(x, -LANE_HALF) for x in xs]),
            "right_lane_mark_type": "NONE",
        },
        "2": {  # left lane, driving -x: its right boundary is the same centre line, reversed
            "id": 2,
            "left_lane_boundary": map_points([(x, LANE_HALF) for x in xs[::-1]]),
            "left_lane_mark_type": "NONE",
            "right_lane_boundary": centre[::-1],
            "right_lane_mark_type": "DASHED_WHITE",
        },
    }
    return {
        "lane_segments": lanes,
        "pedestrian_crossings": {
            "10": {
                "id": 10,
                "edge1": map_points([(15, -ROAD_HALF), (15, ROAD_HALF)]),
                "edge2": map_points([(19, -ROAD_HALF), (19, ROAD_HALF)]),
            }
        },
        "drivable_areas": {
            "20": {
                "id": 20,
                "area_boundary": map_points(
                    [(-100, -ROAD_HALF), (100, -ROAD_HALF), (100, ROAD_HALF), (-100, ROAD_HALF)]
                ),
            }
        },
    }


def build_av2_log(root, log_id: str = "log0", frames: int = 3, skip_camera_frame: int | None = None) -> Path:
    """Write the log; ``skip_camera_frame`` leaves out one side camera's image of that frame
    (so the frame has no complete set and is skipped)."""
    log = Path(root) / log_id
    (log / "calibration").mkdir(parents=True, exist_ok=True)
    (log / "map").mkdir(parents=True, exist_ok=True)
    ks, sizes = [], []
    for i, _ in enumerate(AV2_CAM_NAMES):
        w, h = (155, 204) if i == 0 else (204, 155)
        f = 0.55 * max(w, h)
        ks.append((f, f, w / 2.0, h / 2.0))
        sizes.append((w, h))
    feather.write_feather(
        pa.table(
            {
                "sensor_name": list(AV2_CAM_NAMES),
                "fx_px": [k[0] for k in ks],
                "fy_px": [k[1] for k in ks],
                "cx_px": [k[2] for k in ks],
                "cy_px": [k[3] for k in ks],
                "k1": [0.0] * 7,
                "k2": [0.0] * 7,
                "k3": [0.0] * 7,
                "height_px": [s[1] for s in sizes],
                "width_px": [s[0] for s in sizes],
            }
        ),
        str(log / "calibration" / "intrinsics.feather"),
    )
    ext = [_cam2ego(y) for y in CAM_YAWS_DEG]
    feather.write_feather(
        pa.table({"sensor_name": list(AV2_CAM_NAMES), **_pose_columns(ext)}),
        str(log / "calibration" / "egovehicle_SE3_sensor.feather"),
    )
    stamps = [T0_NS + k * FRAME_PERIOD_NS for k in range(frames)]
    poses = []
    for k in range(frames):
        m = np.eye(4)
        x = FRAME_STEP_M * k
        m[:3, 3] = [x, 0.0, SLOPE * x]
        poses.append(m)
    feather.write_feather(
        pa.table({"timestamp_ns": stamps, **_pose_columns(poses)}), str(log / "city_SE3_egovehicle.feather")
    )
    (log / "map" / f"log_map_archive_{log_id}____PIT_city_1.json").write_text(json.dumps(road_map()))
    g = np.random.default_rng(0)
    for ci, cam in enumerate(AV2_CAM_NAMES):
        folder = log / "sensors" / "cameras" / cam
        folder.mkdir(parents=True, exist_ok=True)
        w, h = sizes[ci]
        for k, t in enumerate(stamps):
            if skip_camera_frame == k and ci == 5:
                continue
            img = g.integers(0, 255, (h, w, 3), dtype=np.uint8)
            cv2.imwrite(str(folder / f"{t + 3_000_000 * ci}.jpg"), img)  # cameras a few ms apart
    return log
