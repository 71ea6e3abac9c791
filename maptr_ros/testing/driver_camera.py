"""Test helper process (``python -m maptr_ros.testing.driver_camera``): cameras as a car's drivers publish them.

Unlike :mod:`maptr_ros.testing.camera_publisher` (absolute ``/cam_*`` topics, ``map -> base_link``,
a lidar frame on tf), this one publishes what a real stack has: topic names relative to its
namespace (``--ros-args``-free: ``--ns /perception`` gives ``/perception/cam_front/...``), raw
images in a driver's encoding (``--encoding``: bgr8, bayer_rggb8, uyvy, mono16, ...) or JPEGs
(``--compressed``), optionally rendered through a lens distortion (``--distortion plumb_bob`` /
``rational_polynomial`` / ``equidistant``, with D, the raw K and P = the pinhole matrix in
CameraInfo), ``odom -> base_link`` on /tf (``--fixed map`` for ``map``), the cameras on
/tf_static and a lidar frame only with ``--lidar-z`` (the nuScenes lidar_top pose moved up by
that many metres). Frame i at ``--rate`` Hz shows :func:`maptr_ros.testing.frames.frame_image`;
every frame is logged as a JSON line to ``--log``. Starts once every image topic has a
subscriber; runs until ``--frames`` frames are out or SIGTERM / SIGINT.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import TransformStamped
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from tf2_msgs.msg import TFMessage

from maptr_ros.geometry import matrix_to_quat_xyzw
from maptr_ros.ros.convert import ns_to_time
from maptr_ros.ros.image_codec import encode_compressed
from maptr_ros.testing.distortion import DISTORTIONS, distort, distortion_maps, mosaic, raw_k
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, ODOM_FRAME


def transform(parent: str, child: str, matrix: np.ndarray, stamp) -> TransformStamped:
    ts = TransformStamped()
    ts.header.frame_id, ts.child_frame_id, ts.header.stamp = parent, child, stamp
    t, q = matrix[:3, 3], matrix_to_quat_xyzw(matrix[:3, :3])
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = map(float, t)
    r = ts.transform.rotation
    r.x, r.y, r.z, r.w = map(float, q)
    return ts


def encode(img: np.ndarray, encoding: str) -> Image:
    """BGR (H, W, 3) -> a raw Image in a driver's encoding."""
    h, w = img.shape[:2]
    if encoding == "bgr8":
        data, step = img.tobytes(), 3 * w
    elif encoding.startswith("bayer_"):
        data, step = mosaic(img, encoding).tobytes(), w
    elif encoding == "mono16":
        import cv2

        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype("<u2") * 257
        data, step = grey.tobytes(), 2 * w
    else:
        raise SystemExit(f"driver_camera: cannot encode '{encoding}'")
    return Image(height=h, width=w, encoding=encoding, step=step, is_bigendian=0, data=data)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="", help="namespace of the helper node (its topics are relative)")
    ap.add_argument("--rate", type=float, default=12.0)
    ap.add_argument("--frames", type=int, default=1 << 30)
    ap.add_argument("--scale", type=float, default=0.2, help="image size / 1600x900")
    ap.add_argument("--compressed", action="store_true", help="JPEG CompressedImage (else raw Image)")
    ap.add_argument("--encoding", default="bgr8")
    ap.add_argument("--distortion", default="", choices=["", *DISTORTIONS])
    ap.add_argument("--fixed", default=ODOM_FRAME, help="parent of base_link on /tf")
    ap.add_argument("--speed", type=float, default=5.0)
    ap.add_argument("--lidar-z", type=float, default=None, help="publish lidar_top this far above its pose")
    ap.add_argument("--log", default="")
    args = ap.parse_args(argv)
    rclpy.init(args=[])
    node = rclpy.create_node("test_driver_camera", namespace=args.ns or "/")
    rig, cams = make_rig(args.scale)
    suffix = "image_raw/compressed" if args.compressed else "image_raw"
    img_type = CompressedImage if args.compressed else Image
    pub_img = {c: node.create_publisher(img_type, f"{c}/{suffix}", 5) for c in cams}
    pub_info = {c: node.create_publisher(CameraInfo, f"{c}/camera_info", 5) for c in cams}
    pub_tf = node.create_publisher(TFMessage, "/tf", 100)
    static_qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    pub_static = node.create_publisher(TFMessage, "/tf_static", static_qos)
    infos, maps = {}, {}
    for k, c in enumerate(cams):
        p = rig.intrinsics[k]
        kr = raw_k(p) if args.distortion else p
        d = DISTORTIONS[args.distortion] if args.distortion else (0.0,) * 5
        infos[c] = CameraInfo(
            width=rig.width,
            height=rig.height,
            distortion_model=args.distortion or "plumb_bob",
            k=kr.ravel().tolist(),
            d=[float(v) for v in d],
            r=np.eye(3).ravel().tolist(),
            p=np.hstack([p, np.zeros((3, 1))]).ravel().tolist(),
        )
        if args.distortion:
            maps[c] = (kr, d, p, distortion_maps(kr, d, args.distortion, p, (rig.width, rig.height)))
    log = open(args.log, "w") if args.log else None
    try:
        while not all(p.get_subscription_count() for p in pub_img.values()):
            rclpy.spin_once(node, timeout_sec=0.05)
        t0 = ns_to_time(stamp_ns(0, args.rate))
        statics = [transform(BASE_FRAME, c, rig.cam2ego[k], t0) for k, c in enumerate(cams)]
        if args.lidar_z is not None:
            lidar = rig.lidar2ego.copy()
            lidar[2, 3] += args.lidar_z
            statics.append(transform(BASE_FRAME, LIDAR_FRAME, lidar, t0))
        pub_static.publish(TFMessage(transforms=statics))
        t_start = time.monotonic()
        for i in range(args.frames):
            stamp = ns_to_time(stamp_ns(i, args.rate))
            ego = np.eye(4)
            ego[0, 3] = args.speed * i / args.rate
            pub_tf.publish(TFMessage(transforms=[transform(args.fixed, BASE_FRAME, ego, stamp)]))
            for k, c in enumerate(cams):
                img = frame_image(k, i, rig.width, rig.height)
                if args.distortion:
                    kr, d, p, m = maps[c]
                    img = distort(img, kr, d, args.distortion, p, m)
                if args.compressed:
                    msg = CompressedImage(format="jpeg", data=encode_compressed(img, "jpeg", 90))
                else:
                    msg = encode(img, args.encoding)
                msg.header.stamp, msg.header.frame_id = stamp, c
                infos[c].header.stamp, infos[c].header.frame_id = stamp, c
                pub_info[c].publish(infos[c])
                pub_img[c].publish(msg)
            if log:
                log.write(json.dumps({"i": i, "stamp_ns": stamp_ns(i, args.rate), "t": time.time()}) + "\n")
                log.flush()
            rclpy.spin_once(node, timeout_sec=0.0)
            delay = t_start + (i + 1) / args.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if log:
            log.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
