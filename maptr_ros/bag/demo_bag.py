"""A rosbag2 MCAP bag of one synthetic drive (the ``maptr-make-demo-bag`` tool writes it).

Contents (docs/DESIGN.md "ROS topics"):

* ``/<cam>/image_raw/compressed`` (sensor_msgs/CompressedImage, JPEG) and ``/<cam>/camera_info``
  for the six cameras at 12 Hz, every camera stamped with the frame's time;
* ``/tf_static`` once at the start (transient local): ``base_link -> <cam>`` and
  ``base_link -> lidar_top``;
* ``/tf``: ``map -> odom`` (identity: the synthetic odometry does not drift) and
  ``odom -> base_link`` (the ego pose) at every image stamp, as a car's localization and
  odometry publish them (REP 105): the node's default ``fixed_frame`` is ``odom``;
* ``/map/gt`` (maptr_msgs/MapElementArray): the frame's ground truth in the output frame
  (``base_link`` unless told otherwise), stamped like the images; ``instance_id`` is the element's
  GT identity, the same in every frame (:class:`maptr_ros.data.gt_identity.GtIdentities`);
* ``/map/gt_lanes`` (maptr_msgs/LaneArray) and ``/map/gt_drivable`` (nav_msgs/OccupancyGrid,
  0.2 m over the model's range): the layout's lanes and road surface in the same frame and stamp
  (:func:`lane_gt_messages`; lane connectors through junctions are the lanes whose two border
  kinds are both ``KIND_UNKNOWN``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maptr_ros.elements import elements_from_vectors, transform_elements
from maptr_ros.geometry import output_from_lidar
from maptr_ros.ros.image_codec import encode_compressed
from maptr_ros.vocabulary import BASE_FRAME, CLASS_NAMES, LIDAR_FRAME, MAP_FRAME, ODOM_FRAME

from . import messages as M
from . import topics as T
from .io import BagWriter
from .typestore import ELEMENT_ARRAY, LANE_ARRAY, OCCUPANCY_GRID

# Start of the bag's clock (2024-01-01T00:00:00Z): stamps never start at 0 (tf's "latest").
DEFAULT_START_NS = 1_704_067_200_000_000_000

DEMO_FRAMES = 48
"""Frames of the demo's drive (4 s at 12 Hz): the defaults of ``maptr-demo`` and ``maptr-make-demo-bag``."""
DEMO_IMAGE_SCALE = 0.5
"""Image size of the demo's drive relative to 1600x900 (800x450)."""
DEMO_KIND = "crossing"
"""Road layout of the demo's drive."""
DEMO_SEED = 0
"""Synthetic world seed of the demo's drive."""


def output_transform(frame: str, lidar2ego, ego2global) -> np.ndarray:
    """``T_frame_lidar`` (4x4) for an output frame of ``lidar_top``, ``base_link`` or ``map``, points
    on the ground plane (the rule of :func:`maptr_ros.geometry.output_from_lidar`)."""
    if frame not in (LIDAR_FRAME, BASE_FRAME, MAP_FRAME):
        raise ValueError(f"output frame must be {LIDAR_FRAME}, {BASE_FRAME} or {MAP_FRAME}, got '{frame}'")
    return output_from_lidar(
        lidar2ego, ego2global if frame == MAP_FRAME else None, output_is_lidar=frame == LIDAR_FRAME
    )


def gt_message(stamp_ns: int, vectors, out_from_lidar: np.ndarray, frame: str, class_names):
    """/map/gt message: GT vectors (lidar frame, (n, 2)) moved into ``frame``; score 1."""
    elements = transform_elements(out_from_lidar, elements_from_vectors(vectors, class_names))
    return M.element_array(stamp_ns, frame, elements, class_names, model_name="ground_truth")


def lane_gt_to_messages(stamp_ns: int, gt, out_from_lidar, frame: str, pc_range=None) -> tuple:
    """(``/map/gt_lanes``, ``/map/gt_drivable``) rclpy messages of lane ground truth ``gt`` (a
    :class:`~maptr_ros.lanes.synthetic_gt.LaneGroundTruth` in the LiDAR frame of the GT vectors),
    moved into ``frame`` by ``out_from_lidar`` (4x4); the grid at
    :class:`~maptr_ros.lanes.config.LaneConfig`'s resolution over ``pc_range`` (default: the
    model config's), unknown outside it. The demo bag and the nuScenes converter write these."""
    from maptr_ros.lanes.config import LaneConfig
    from maptr_ros.lanes.drivable import grid_frame, polygon_grid
    from maptr_ros.lanes.lane import moved_lane
    from maptr_ros.model.config import PC_RANGE
    from maptr_ros.ros.convert import ns_to_time
    from maptr_ros.ros.lane_messages import grid_to_msg, lanes_to_msg

    stamp = ns_to_time(stamp_ns)
    lanes = [moved_lane(lane, out_from_lidar) for lane in gt.lanes]
    grid = polygon_grid(
        gt.drivable, grid_frame(pc_range or PC_RANGE, LaneConfig().resolution, out_from_lidar)
    )
    return lanes_to_msg(lanes, stamp, frame, T.GT_MODEL_NAME), grid_to_msg(grid, stamp, frame)


def lane_gt_messages(stamp_ns: int, layout, lidar2global, out_from_lidar, frame: str, pc_range=None):
    """(``/map/gt_lanes``, ``/map/gt_drivable``) rclpy messages of the layout around the frame whose
    LiDAR pose is ``lidar2global`` (:func:`lane_gt_to_messages`)."""
    from maptr_ros.lanes.synthetic_gt import layout_lane_ground_truth

    gt = layout_lane_ground_truth(layout, lidar2global)
    return lane_gt_to_messages(stamp_ns, gt, out_from_lidar, frame, pc_range)


def write_lane_gt(bag: BagWriter, stamp_ns: int, messages: tuple) -> None:
    """Write the (``/map/gt_lanes``, ``/map/gt_drivable``) rclpy messages at ``stamp_ns``."""
    from rclpy.serialization import serialize_message

    lanes, grid = messages
    bag.write_raw(T.GT_LANES, LANE_ARRAY, stamp_ns, serialize_message(lanes))
    bag.write_raw(T.GT_DRIVABLE, OCCUPANCY_GRID, stamp_ns, serialize_message(grid))


def ego_transforms(stamp_ns: int, ego2global) -> object:
    """TFMessage with ``map -> odom`` (identity) and ``odom -> base_link`` (``ego2global``, 4x4)."""
    return M.tf_message(
        [
            M.transform_stamped(stamp_ns, MAP_FRAME, ODOM_FRAME, np.eye(4)),
            M.transform_stamped(stamp_ns, ODOM_FRAME, BASE_FRAME, ego2global),
        ]
    )


def static_transforms(stamp_ns: int, cam_frames, cam2ego, lidar2ego) -> object:
    """TFMessage with ``base_link -> cameras`` and ``base_link -> lidar_top``."""
    tfs = [M.transform_stamped(stamp_ns, BASE_FRAME, f, c) for f, c in zip(cam_frames, cam2ego)]
    tfs.append(M.transform_stamped(stamp_ns, BASE_FRAME, LIDAR_FRAME, lidar2ego))
    return M.tf_message(tfs)


def write_demo_bag(
    out: str | Path,
    frames: int = 48,
    seed: int = 0,
    image_scale: float = 1.0,
    split: str = "val",
    output_frame: str | None = None,
    jpeg_quality: int = 90,
    start_ns: int = DEFAULT_START_NS,
    kind: str | None = None,
    progress: bool = True,
) -> dict:
    """Render ``frames`` frames of one synthetic drive into the bag ``out``.

    Returns a summary dict (frames, stamps_ns, cameras, image size, output frame).
    """
    from tqdm import tqdm

    from maptr_ros.data.gt_identity import GtIdentities
    from maptr_ros.data.synthetic import SyntheticDataset
    from maptr_ros.lanes.synthetic_gt import frame_lidar2global

    frame = output_frame or T.node_params().output_frame
    data = SyntheticDataset(
        split=split,
        num_scenes=1,
        frames_per_scene=frames,
        seed=seed,
        image_scale=image_scale,
        with_depth=False,
        kind=kind,
    )
    if len(data) < frames:
        raise ValueError(f"the synthetic world gave {len(data)} frames, {frames} asked for")
    custom = {
        "maptr.source": "synthetic",
        "maptr.split": split,
        "maptr.seed": seed,
        "maptr.kind": kind or "any",
        "maptr.frames": frames,
        "maptr.image_scale": image_scale,
        "maptr.output_frame": frame,
    }
    stamps, t_first, size = [], None, None
    identities = GtIdentities()  # one GT instance id per element across the drive
    with BagWriter(out, custom) as bag:
        for i in tqdm(range(frames), desc="demo bag", unit="frame", disable=not progress):
            s = data[i]
            t_first = s["timestamp"] if t_first is None else t_first
            ns = start_ns + (int(s["timestamp"]) - int(t_first)) * 1000
            cams = [c.lower() for c in s["cam_names"]]
            if i == 0:
                bag.write(
                    T.TF_STATIC, M.TF_MESSAGE, ns, static_transforms(ns, cams, s["cam2ego"], s["lidar2ego"])
                )
            bag.write(T.TF, M.TF_MESSAGE, ns, ego_transforms(ns, s["ego2global"]))
            for cam, img, k in zip(cams, s["images"], s["intrinsics"]):
                h, w = img.shape[:2]
                size = (w, h)
                bag.write(T.info_topic(cam), M.CAMERA_INFO, ns, M.camera_info(ns, cam, k, w, h))
                bag.write(
                    T.image_topic(cam),
                    M.COMPRESSED_IMAGE,
                    ns,
                    M.compressed_image(ns, cam, encode_compressed(img, "jpeg", jpeg_quality)),
                )
            out_T = output_transform(frame, s["lidar2ego"], s["ego2global"])
            identities.assign(s["vectors"], s["ego2global"] @ s["lidar2ego"])
            bag.write(
                T.GT,
                ELEMENT_ARRAY,
                ns,
                gt_message(ns, s["vectors"], out_T, frame, CLASS_NAMES),
            )
            scene, lidar2global = frame_lidar2global(data, i)
            write_lane_gt(bag, ns, lane_gt_messages(ns, scene.layout, lidar2global, out_T, frame))
            stamps.append(ns)
    return {
        "frames": frames,
        "stamps_ns": stamps,
        "image_size": size,
        "output_frame": frame,
        "path": str(out),
    }
