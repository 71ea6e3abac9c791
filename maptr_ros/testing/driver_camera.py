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
import sys

import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from tf2_msgs.msg import TFMessage

from maptr_ros.ros.convert import ns_to_time
from maptr_ros.ros.image_codec import encode_compressed
from maptr_ros.testing.distortion import DISTORTIONS, distort, distortion_maps, mosaic, raw_k
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.testing.helper_node import helper_node
from maptr_ros.testing.paced import run_paced
from maptr_ros.testing.rig_topics import camera_info, create_rig_publishers, transform_msg
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, ODOM_FRAME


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
    rig, cams = make_rig(args.scale)
    infos, maps = {}, {}
    for k, c in enumerate(cams):
        p = rig.intrinsics[k]
        kr = raw_k(p) if args.distortion else p
        d = DISTORTIONS[args.distortion] if args.distortion else (0.0,) * 5
        infos[c] = camera_info(rig.width, rig.height, kr, p, d, args.distortion or "plumb_bob")
        if args.distortion:
            maps[c] = (kr, d, p, distortion_maps(kr, d, args.distortion, p, (rig.width, rig.height)))

    def send_statics():
        t0 = ns_to_time(stamp_ns(0, args.rate))
        statics = [transform_msg(BASE_FRAME, c, rig.cam2ego[k], t0) for k, c in enumerate(cams)]
        if args.lidar_z is not None:
            lidar = rig.lidar2ego.copy()
            lidar[2, 3] += args.lidar_z
            statics.append(transform_msg(BASE_FRAME, LIDAR_FRAME, lidar, t0))
        pubs.tf_static.publish(TFMessage(transforms=statics))

    def send_frame(i):
        stamp = ns_to_time(stamp_ns(i, args.rate))
        ego = np.eye(4)
        ego[0, 3] = args.speed * i / args.rate
        pubs.tf.publish(TFMessage(transforms=[transform_msg(args.fixed, BASE_FRAME, ego, stamp)]))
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
            pubs.infos[c].publish(infos[c])
            pubs.images[c].publish(msg)
        return {"i": i, "stamp_ns": stamp_ns(i, args.rate)}

    with helper_node("test_driver_camera", namespace=args.ns, init_args=[]) as node:
        pubs = create_rig_publishers(node, cams, compressed=args.compressed, prefix="")
        run_paced(
            node, pubs.images.values(), args.frames, args.rate, send_frame, args.log, start=send_statics
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
