"""``maptr-make-demo-bag OUT``: a rosbag2 MCAP bag of one synthetic drive.

Contents (docs/DESIGN.md "ROS topics"):

* ``/<cam>/image_raw/compressed`` (sensor_msgs/CompressedImage, JPEG) and ``/<cam>/camera_info``
  for the six cameras at 12 Hz, every camera stamped with the frame's time;
* ``/tf_static`` once at the start (transient local): ``base_link -> <cam>`` and
  ``base_link -> lidar_top``;
* ``/tf``: ``map -> base_link`` at every image stamp;
* ``/map/gt`` (maptr_msgs/MapElementArray): the frame's ground truth in the output frame
  (``base_link`` unless told otherwise), stamped like the images.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from maptr_ros.pipeline import transform_points
from maptr_ros.ros.image_codec import encode_compressed

from . import messages as M
from . import topics as T
from .io import BagWriter

# Start of the bag's clock (2024-01-01T00:00:00Z): stamps never start at 0 (tf's "latest").
DEFAULT_START_NS = 1_704_067_200_000_000_000


def ground_drop(lidar2ego: np.ndarray) -> np.ndarray:
    """Moves 2-D map points from the lidar plane (z_lidar = 0) down to the ground (z_ego = 0),
    as the node does with its outputs."""
    drop = np.eye(4)
    drop[2, 3] = -float(np.asarray(lidar2ego)[2, 3])
    return drop


def output_from_lidar(frame: str, lidar2ego: np.ndarray, ego2global: np.ndarray) -> np.ndarray:
    """``T_frame_lidar`` (4x4) for an output frame of ``lidar_top``, ``base_link`` or ``map``,
    with the points put on the ground plane (:func:`ground_drop`)."""
    lidar2ego = np.asarray(lidar2ego, dtype=np.float64)
    if frame == T.LIDAR_FRAME:
        out = np.eye(4)
    elif frame == T.BASE_FRAME:
        out = lidar2ego
    elif frame == T.MAP_FRAME:
        out = np.asarray(ego2global, dtype=np.float64) @ lidar2ego
    else:
        raise ValueError(
            f"output frame must be {T.LIDAR_FRAME}, {T.BASE_FRAME} or {T.MAP_FRAME}, got '{frame}'"
        )
    return out @ ground_drop(lidar2ego)


def gt_message(stamp_ns: int, vectors, out_from_lidar: np.ndarray, frame: str, class_names):
    """/map/gt message: GT vectors (lidar frame, (n,2)) moved into ``frame``; score 1."""
    elements = [
        (v["cls"], 1.0, transform_points(out_from_lidar, v["pts"]))
        for v in vectors
        if int(v["cls"]) < len(class_names)
    ]
    return M.element_array(stamp_ns, frame, elements, class_names, model_name="ground_truth")


def static_transforms(stamp_ns: int, cam_frames, cam2ego, lidar2ego) -> object:
    """TFMessage with ``base_link -> cameras`` and ``base_link -> lidar_top``."""
    tfs = [M.transform_stamped(stamp_ns, T.BASE_FRAME, f, c) for f, c in zip(cam_frames, cam2ego)]
    tfs.append(M.transform_stamped(stamp_ns, T.BASE_FRAME, T.LIDAR_FRAME, lidar2ego))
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

    from maptr_ros.data.synthetic import SyntheticDataset
    from maptr_ros.model.config import CLASS_NAMES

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
            ego = M.transform_stamped(ns, T.MAP_FRAME, T.BASE_FRAME, s["ego2global"])
            bag.write(T.TF, M.TF_MESSAGE, ns, M.tf_message([ego]))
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
            out_T = output_from_lidar(frame, s["lidar2ego"], s["ego2global"])
            bag.write(
                T.GT,
                "maptr_msgs/msg/MapElementArray",
                ns,
                gt_message(ns, s["vectors"], out_T, frame, CLASS_NAMES),
            )
            stamps.append(ns)
    return {
        "frames": frames,
        "stamps_ns": stamps,
        "image_size": size,
        "output_frame": frame,
        "path": str(out),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="maptr-make-demo-bag", description=__doc__.split("\n\n")[0])
    p.add_argument("out", help="bag folder to create (must not exist)")
    p.add_argument("--frames", type=int, default=48, help="frames at 12 Hz (default 48 = 4 s)")
    p.add_argument("--seed", type=int, default=0, help="synthetic world seed")
    p.add_argument("--split", default="val", choices=("train", "val"))
    p.add_argument("--image-scale", type=float, default=1.0, help="render smaller images (1.0 = 1600x900)")
    p.add_argument(
        "--output-frame",
        default=None,
        help="frame of /map/gt (default: output_frame of config/map_node.yaml)",
    )
    p.add_argument("--jpeg-quality", type=int, default=90)
    p.add_argument(
        "--kind",
        default=None,
        choices=("road", "tjunction", "crossing"),
        help="road layout (default: the synthetic world picks one)",
    )
    a = p.parse_args(argv)
    info = write_demo_bag(
        a.out, a.frames, a.seed, a.image_scale, a.split, a.output_frame, a.jpeg_quality, kind=a.kind
    )
    w, h = info["image_size"]
    print(
        f"wrote {a.out}: {info['frames']} frames x 6 cameras ({w}x{h}), /map/gt in '{info['output_frame']}'"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
