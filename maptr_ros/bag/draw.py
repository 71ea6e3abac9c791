"""Pictures of a recorded replay (the ``maptr-draw-bag`` tool runs :func:`draw_bag`).

For the frames of the recording (every ground-truth or output stamp):

* ``bev_<i>.png``: ground truth next to the node's output in bird's-eye view (lidar frame,
  perception range), for every ``--every``-th frame and the last one;
* ``cameras_<i>.png``: the six camera images with the output projected onto them (images and
  calibration from the input bag named in the recording, or ``--input``);
* ``replay.mp4`` (``.avi`` where no MP4 encoder exists): every frame, cameras and BEV side by side.

Frames without an output (dropped by the node) show the ground truth and say so. Where the
recording holds ``/map/lanes`` / ``/map/drivable`` (and the GT ``/map/gt_lanes`` /
``/map/gt_drivable``), the BEV panels show the lanes and the drivable grid beneath the elements.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from maptr_ros.elements import transform_elements
from maptr_ros.vocabulary import BASE_FRAME

from . import messages as M
from . import topics as T
from .inputs import BagInputs, load_transforms
from .io import BagReader
from .remap import Adapter
from .score import read_recording

VIDEO_FPS = 12.0


def _lidar_mover(out_bag: Path, lidar_frame: str):
    """(frame, stamp) -> T_lidar_frame from the recording's transforms (rig pose as fallback)."""
    from maptr_ros.data.rig import nuscenes_rig
    from maptr_ros.ros.tf_buffer import TransformError

    tf = load_transforms(BagReader(out_bag))
    fallback = np.linalg.inv(nuscenes_rig().lidar2ego)
    warned = []

    def mover(frame: str, stamp: int) -> np.ndarray:
        try:
            return tf.lookup(lidar_frame, frame, stamp)
        except TransformError as exc:
            if frame.lower() == BASE_FRAME:
                if not warned:
                    warned.append(1)
                    print(f"WARNING: {exc}; drawing with the nuScenes rig's lidar pose", file=sys.stderr)
                return fallback
            raise

    return mover


def _replay_params(custom: dict):
    """Node parameters the replay ran with (defaults + what the recording's metadata says)."""
    values = {}
    if custom.get("maptr.cameras"):
        values["cameras"] = json.loads(custom["maptr.cameras"])
    if custom.get("maptr.anchor_camera"):
        values["anchor_camera"] = custom["maptr.anchor_camera"]
    if custom.get("maptr.sync_slop_s"):
        values["sync_slop_s"] = float(custom["maptr.sync_slop_s"])
    template = custom.get("maptr.image_topic", "")
    if template:  # a name under each camera ('{camera}/...' in older recordings)
        from maptr_ros.ros.node_params import legacy_camera_topic

        values["compressed"] = template.endswith("/compressed")
        key = "image_topic" if values["compressed"] else "raw_image_topic"
        values[key] = legacy_camera_topic(key, template)[0]
    return T.node_params().with_values(values)


def _replay_adapter(custom: dict) -> dict:
    return dict(
        remap=json.loads(custom.get("maptr.remap", "[]") or "[]"),
        conventional=custom.get("maptr.conventional_names") == "True",
        static_from_tf=custom.get("maptr.static_from_tf") == "True",
    )


def lane_layers(out_bag: Path, mover) -> tuple:
    """({stamp: LaneLayer} of the outputs, {stamp: LaneLayer} of the GT) in the lidar frame
    (``mover(frame, stamp)`` -> T_lidar_frame); empty without lane topics."""
    from maptr_ros.lanes.lane import moved_lane
    from maptr_ros.viz.bev import LaneLayer

    from .lane_score import read_lane_topics

    def layers(lanes_topic, grid_topic):
        lanes, grids, lane_frame, grid_frame = read_lane_topics(out_bag, lanes_topic, grid_topic)
        out = {}
        for s in set(lanes) | set(grids):
            try:
                moved = [moved_lane(lane, mover(lane_frame, s)) for lane in lanes.get(s, [])]
                grid = grids.get(s)
                grid = None if grid is None else (*grid, mover(grid_frame, s))
            except LookupError as exc:
                print(f"WARNING: lanes of frame {s}: {exc}", file=sys.stderr)
                continue
            out[s] = LaneLayer(moved, grid)
        return out

    return layers(T.LANES, T.DRIVABLE), layers(T.GT_LANES, T.GT_DRIVABLE)


def camera_pictures(input_bag, custom: dict, stamps: set, preds_lidar: dict, gt_lidar: dict):
    """{stamp: camera tile (BGR)} with the output (or the GT where none) drawn on the images."""
    from maptr_ros.viz.cameras import draw_on_cameras
    from maptr_ros.viz.tile import tile_cameras

    params = _replay_params(custom)
    reader = BagReader(input_bag)
    a = _replay_adapter(custom)
    adapter = Adapter.for_bag(reader, a["remap"], a["conventional"], a["static_from_tf"], params=params)
    inputs = BagInputs(reader, params, adapter)
    topics = [
        t
        for t, m in reader.topics.items()
        if m in (M.COMPRESSED_IMAGE, M.IMAGE, M.CAMERA_INFO) or m == M.TF_MESSAGE
    ]
    out = {}
    for kind, fs in inputs.stream(topics=topics):
        if kind != "set" or fs.stamp_ns not in stamps:
            continue
        try:
            images, sizes, frames = inputs.decode_images(fs)
            calib, _ = inputs.calibrate(fs, sizes, frames)
        except (ValueError, LookupError) as exc:
            print(f"WARNING: frame {fs.stamp_ns}: {exc}", file=sys.stderr)
            continue
        elements = preds_lidar.get(fs.stamp_ns)
        drawn = draw_on_cameras(
            images,
            calib["intrinsics"],
            calib["cam2ego"],
            calib["lidar2ego"],
            elements if elements is not None else gt_lidar.get(fs.stamp_ns, []),
            planar=False,  # points on the ground plane, in the lidar frame (3-D)
        )
        out[fs.stamp_ns] = tile_cameras(drawn, [c.upper() for c in params.cameras], width=480)
    return out


def _video_writer(path: Path, size):
    for suffix, codec in ((".mp4", "mp4v"), (".avi", "MJPG")):
        p = path.with_suffix(suffix)
        w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*codec), VIDEO_FPS, size)
        if w.isOpened():
            return w, p
        w.release()
    raise RuntimeError(f"{path}: OpenCV can write neither MP4 nor AVI video here")


def draw_bag(
    out_bag,
    out_dir,
    input_bag=None,
    every: int = 12,
    video: bool = True,
    cameras: bool = True,
    score_threshold: float | None = None,
    progress: bool = True,
) -> dict:
    """Write the pictures of a recording into ``out_dir``; returns {"png": [...], "video": path}."""
    from tqdm import tqdm

    from maptr_ros.viz.bev import draw_bev
    from maptr_ros.viz.tile import save_png, side_by_side

    out_bag, out_dir = Path(out_bag), Path(out_dir)
    rec = read_recording(out_bag)
    stamps = sorted(set(rec.gt) | set(rec.preds))
    if not stamps:
        raise ValueError(f"{out_bag}: neither {T.GT} nor {T.ELEMENTS} messages to draw")
    params = T.node_params()
    mover = _lidar_mover(out_bag, params.lidar_frame)
    names = tuple(rec.pred_classes or rec.gt_classes)
    gt_lidar = {
        s: [e for e in transform_elements(mover(rec.gt_frame, s), items) if e.class_id < len(names)]
        for s, items in rec.gt.items()
    }
    preds_lidar = {s: transform_elements(mover(rec.pred_frame, s), items) for s, items in rec.preds.items()}
    pred_layers, gt_layers = lane_layers(out_bag, mover)
    thr = 0.0 if score_threshold is None else score_threshold
    selected = set(stamps[:: max(1, every)]) | {stamps[-1]}
    input_bag = input_bag or rec.custom.get("maptr.input_bag")
    tiles = {}
    if cameras and input_bag and Path(input_bag).exists():
        tiles = camera_pictures(
            input_bag, rec.custom, set(stamps) if video else selected, preds_lidar, gt_lidar
        )
    elif cameras:
        print(f"WARNING: input bag {input_bag!r} not found: no camera pictures", file=sys.stderr)
    out_dir.mkdir(parents=True, exist_ok=True)
    pngs, writer, video_path, size = [], None, None, None
    t0 = stamps[0]
    for i, s in enumerate(tqdm(stamps, desc="pictures", unit="frame", disable=not progress)):
        status = "" if s in rec.preds else "  NO OUTPUT (dropped)"
        bev = draw_bev(
            gt_lidar.get(s),
            preds_lidar.get(s, []),
            thr,
            f"frame {i}  t = {(s - t0) / 1e9:.2f} s{status}",
            class_names=names,
            gt_layer=gt_layers.get(s),
            pred_layer=pred_layers.get(s),
        )
        if s in selected:
            pngs.append(save_png(str(out_dir / f"bev_{i:04d}.png"), bev))
            if s in tiles:
                pngs.append(save_png(str(out_dir / f"cameras_{i:04d}.png"), tiles[s]))
        if video:
            frame = side_by_side(tiles[s], bev) if s in tiles else bev
            if writer is None:
                size = (frame.shape[1] // 2 * 2, frame.shape[0] // 2 * 2)
                writer, video_path = _video_writer(out_dir / "replay.mp4", size)
            writer.write(cv2.resize(frame, size, interpolation=cv2.INTER_AREA))
    if writer is not None:
        writer.release()
    return {"png": pngs, "video": str(video_path) if video_path else None, "frames": len(stamps)}
