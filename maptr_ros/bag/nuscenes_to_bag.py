"""nuScenes scenes as rosbag2 MCAP bags (the ``maptr-convert-nuscenes`` tool runs :func:`convert`).

One bag per scene (``OUT/<scene name>/``), everything stamped with nuScenes' own timestamps:

* ``/<cam>/image_raw/compressed``: every camera sample_data of the scene (key frames and sweeps,
  about 12 Hz; ``--keyframes-only`` for 2 Hz), the original JPEG bytes, frame id = lower-case
  channel (``cam_front``);
* ``/<cam>/camera_info``: the calibrated intrinsics (plumb_bob, no distortion, P = [K | 0]);
* ``/tf_static`` (transient local): ``base_link -> <cam>`` and ``base_link -> lidar_top``;
* ``/tf``: ``map -> base_link`` at every camera and LiDAR sample_data, from its own ego pose
  (what ego-motion compensation between the cameras needs);
* ``/map/gt`` at each key frame: the map ground truth of the official rules
  (:mod:`maptr_ros.data.nuscenes`, LiDAR-centred patch), stamped like the key frame's anchor camera
  image and expressed in the output frame at that time (``base_link`` at the anchor camera's ego
  pose, the frame of the node's outputs, on the ground plane like the node's outputs), so
  outputs and ground truth pair by stamp;
* ``/map/gt_lanes`` (maptr_msgs/LaneArray) and ``/map/gt_drivable`` (nav_msgs/OccupancyGrid, 0.2 m
  over the model's range, unknown outside it) with every ``/map/gt``, same frame and stamp: the
  map expansion's lanes and lane connectors in the patch (:mod:`maptr_ros.lanes.nuscenes_gt`;
  lane ids stable per lane token within the bag; connectors are the lanes whose two border kinds
  are both ``KIND_UNKNOWN``, as in the demo bag) and the road surface (road segments ∪ lanes).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maptr_ros.geometry import transform_from_quat_wxyz
from maptr_ros.vocabulary import BASE_FRAME, CLASS_NAMES, MAP_FRAME, ROS_CAMERA_NAMES

from . import messages as M
from . import topics as T
from .demo_bag import gt_message, lane_gt_to_messages, static_transforms, write_lane_gt
from .io import BagWriter
from .nuscenes_gt import sample_gt, sample_lane_gt
from .typestore import ELEMENT_ARRAY

LIDAR = "LIDAR_TOP"


def _pose_matrix(rotation_wxyz, translation) -> np.ndarray:
    """4x4 of a nuScenes pose record (quaternion w, x, y, z and translation)."""
    return transform_from_quat_wxyz(translation, rotation_wxyz)


@dataclass
class _Event:
    """One message to write: time (ns), kind and what it needs."""

    stamp_ns: int
    order: int  # ties: tf before camera_info before image before gt
    kind: str
    data: dict


def _sample_datas(nusc, first_token: str, scene_token: str, keyframes_only: bool) -> list:
    """The sample_data chain of one channel inside one scene (time order)."""
    out, token = [], first_token
    while token:
        sd = nusc.get("sample_data", token)
        if nusc.get("sample", sd["sample_token"])["scene_token"] != scene_token:
            break
        if sd["is_key_frame"] or not keyframes_only:
            out.append(sd)
        token = sd["next"]
    return out


def scene_events(
    samples, scene: dict, output_frame: str, anchor_channel: str, keyframes_only: bool = False
) -> tuple[list, dict]:
    """All messages of one scene as events (sorted) and the calibration for ``/tf_static``."""
    nusc = samples.nusc
    first = nusc.get("sample", scene["first_sample_token"])
    cams = list(ROS_CAMERA_NAMES)
    channels = [c.upper() for c in cams]
    events, calib = [], {"cam2ego": [], "frames": cams}
    for cam, ch in zip(cams, channels):
        if ch not in first["data"]:
            raise ValueError(f"{samples.dataroot}: scene {scene['name']} has no {ch} images")
        sds = _sample_datas(nusc, first["data"][ch], scene["token"], keyframes_only)
        cs = nusc.get("calibrated_sensor", sds[0]["calibrated_sensor_token"])
        calib["cam2ego"].append(_pose_matrix(cs["rotation"], cs["translation"]))
        for sd in sds:
            cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
            pose = nusc.get("ego_pose", sd["ego_pose_token"])
            ns = int(sd["timestamp"]) * 1000
            events.append(_Event(ns, 0, "tf", {"pose": _pose_matrix(pose["rotation"], pose["translation"])}))
            events.append(
                _Event(
                    ns,
                    1,
                    "info",
                    {
                        "cam": cam,
                        "k": np.asarray(cs["camera_intrinsic"]),
                        "w": int(sd["width"]),
                        "h": int(sd["height"]),
                    },
                )
            )
            events.append(
                _Event(
                    ns,
                    2,
                    "image",
                    {
                        "cam": cam,
                        "path": Path(samples.dataroot) / sd["filename"],
                        "key": bool(sd["is_key_frame"]),
                    },
                )
            )
    lidar_sds = _sample_datas(nusc, first["data"][LIDAR], scene["token"], keyframes_only)
    cs = nusc.get("calibrated_sensor", lidar_sds[0]["calibrated_sensor_token"])
    calib["lidar2ego"] = _pose_matrix(cs["rotation"], cs["translation"])
    for sd in lidar_sds:
        pose = nusc.get("ego_pose", sd["ego_pose_token"])
        events.append(
            _Event(
                int(sd["timestamp"]) * 1000,
                0,
                "tf",
                {"pose": _pose_matrix(pose["rotation"], pose["translation"])},
            )
        )
    from maptr_ros.data.gt_identity import GtIdentities
    from maptr_ros.lanes.nuscenes_gt import LaneIds

    identities = GtIdentities()  # one GT instance id per element across the scene
    lane_ids = LaneIds()  # one lane id per lane token across the scene
    token = scene["first_sample_token"]
    while token:
        c = samples.calibration(token)
        i = [n.upper() for n in c["cam_names"]].index(anchor_channel)
        anchor_ns = int(c["cam_timestamps"][i]) * 1000
        vectors, out_from_lidar = sample_gt(samples, c, i, output_frame, identities)
        lanes = sample_lane_gt(samples, c, lane_ids)
        events.append(
            _Event(
                anchor_ns,
                3,
                "gt",
                {"vectors": vectors, "lanes": lanes, "T": out_from_lidar, "token": token},
            )
        )
        token = nusc.get("sample", token)["next"]
    events.sort(key=lambda e: (e.stamp_ns, e.order))
    return events, calib


def write_scene_bag(
    samples,
    scene: dict,
    out: Path,
    output_frame: str,
    anchor_channel: str,
    keyframes_only: bool = False,
    progress: bool = True,
) -> dict:
    """Convert one scene into the bag ``out``; returns counts."""
    from tqdm import tqdm

    events, calib = scene_events(samples, scene, output_frame, anchor_channel, keyframes_only)
    custom = {
        "maptr.source": "nuscenes",
        "maptr.version": samples.version,
        "maptr.scene": scene["name"],
        "maptr.output_frame": output_frame,
        "maptr.anchor_camera": anchor_channel.lower(),
    }
    counts = {"images": 0, "gt": 0, "gt_lanes": 0, "skipped_images": 0}
    last_tf = None
    with BagWriter(out, custom) as bag:
        t0 = events[0].stamp_ns
        bag.write(
            T.TF_STATIC,
            M.TF_MESSAGE,
            t0,
            static_transforms(t0, calib["frames"], calib["cam2ego"], calib["lidar2ego"]),
        )
        for e in tqdm(events, desc=scene["name"], unit="msg", disable=not progress):
            d = e.data
            if e.kind == "tf":
                if last_tf == e.stamp_ns:
                    continue
                last_tf = e.stamp_ns
                bag.write(
                    T.TF,
                    M.TF_MESSAGE,
                    e.stamp_ns,
                    M.tf_message([M.transform_stamped(e.stamp_ns, MAP_FRAME, BASE_FRAME, d["pose"])]),
                )
            elif e.kind == "info":
                bag.write(
                    T.info_topic(d["cam"]),
                    M.CAMERA_INFO,
                    e.stamp_ns,
                    M.camera_info(e.stamp_ns, d["cam"], d["k"], d["w"], d["h"]),
                )
            elif e.kind == "image":
                if not d["path"].is_file():
                    if d["key"]:
                        raise FileNotFoundError(f"{d['path']}: key-frame image missing")
                    counts["skipped_images"] += 1
                    continue
                bag.write(
                    T.image_topic(d["cam"]),
                    M.COMPRESSED_IMAGE,
                    e.stamp_ns,
                    M.compressed_image(e.stamp_ns, d["cam"], d["path"].read_bytes(), "jpeg"),
                )
                counts["images"] += 1
            else:
                bag.write(
                    T.GT,
                    ELEMENT_ARRAY,
                    e.stamp_ns,
                    gt_message(e.stamp_ns, d["vectors"], d["T"], output_frame, CLASS_NAMES),
                )
                write_lane_gt(
                    bag, e.stamp_ns, lane_gt_to_messages(e.stamp_ns, d["lanes"], d["T"], output_frame)
                )
                counts["gt"] += 1
                counts["gt_lanes"] += len(d["lanes"].lanes)
    if counts["skipped_images"]:
        print(
            f"WARNING: {scene['name']}: {counts['skipped_images']} sweep images are not in "
            f"{samples.dataroot} (sweeps not downloaded?); use --keyframes-only",
            file=sys.stderr,
        )
    return counts


def convert(
    dataroot: str,
    version: str,
    scenes,
    out_dir,
    output_frame: str | None = None,
    keyframes_only: bool = False,
    progress: bool = True,
) -> dict:
    """Convert ``scenes`` (names; all when empty) into ``out_dir/<scene>/`` bags."""
    from maptr_ros.data.nuscenes import NuScenesSamples

    params = T.node_params()
    frame = output_frame or params.output_frame
    samples = NuScenesSamples(dataroot, version, split="all", load_images=False)
    by_name = {s["name"]: s for s in samples.nusc.scene}
    names = list(scenes) or sorted(by_name)
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(
            f"{dataroot} ({version}): unknown scene(s) {unknown}; scenes there: {sorted(by_name)}"
        )
    out_dir = Path(out_dir)
    results = {}
    for name in names:
        results[name] = write_scene_bag(
            samples,
            by_name[name],
            out_dir / name,
            frame,
            params.anchor_camera.upper(),
            keyframes_only,
            progress,
        )
        print(
            f"wrote {out_dir / name}: {results[name]['images']} images, {results[name]['gt']} "
            f"ground-truth frames ({results[name]['gt_lanes']} lanes in all)"
        )
    return results
