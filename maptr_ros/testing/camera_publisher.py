"""Test/benchmark helper process (``python -m maptr_ros.testing.camera_publisher``): plays synthetic camera frames, camera_info and transforms.

Publishes, per frame i at ``--rate`` Hz (camera k stamped ``k * --cam-offset-ms`` after the frame
stamp, like a rig whose cameras fire one after another): an image per camera
(CompressedImage JPEG or raw Image), its CameraInfo, ``map -> base_link`` on /tf (driving forward),
and once ``base_link -> lidar_top`` / ``base_link -> <camera>`` on /tf_static (transient local).
Frame 0 starts once every image topic has a subscriber (the node is active). Faults are scheduled
by frame index (``CAM:FIRST:LAST``): ``--corrupt`` (bytes that are not a JPEG), ``--bad-encoding``
(raw 16UC1), ``--wrong-size`` (half-size image), ``--stop CAM:FIRST`` (camera goes silent),
``--tf-from CAM:FIRST`` (its static transform only appears at frame FIRST), ``--map-tf-until N``
(/tf stops after frame N) and ``--map-tf-gap FIRST:LAST`` (no /tf in those frames): stale
transforms. Every frame is logged as a JSON line to ``--log``.
Runs until ``--frames`` frames are out or SIGTERM / SIGINT.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from sensor_msgs.msg import CompressedImage, Image
from tf2_msgs.msg import TFMessage

from maptr_ros.ros.convert import ns_to_time
from maptr_ros.ros.image_codec import encode_compressed, encode_raw_fields
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.testing.helper_node import helper_node
from maptr_ros.testing.paced import run_paced
from maptr_ros.testing.rig_topics import camera_info, create_rig_publishers, transform_msg
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME


def _ranges(items):
    out = {}
    for item in items or []:
        cam, first, *last = item.split(":")
        out.setdefault(cam, []).append((int(first), int(last[0]) if last else 1 << 30))
    return out


def _active(ranges, cam, i):
    return any(a <= i <= b for a, b in ranges.get(cam, []))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=12.0)
    ap.add_argument("--frames", type=int, default=1 << 30)
    ap.add_argument("--scale", type=float, default=0.2, help="image size / 1600x900")
    ap.add_argument("--raw", default="", help="publish raw Image with this encoding (bgr8/rgb8/mono8)")
    ap.add_argument("--speed", type=float, default=5.0, help="ego speed on /tf, m/s")
    ap.add_argument("--corrupt", action="append")
    ap.add_argument("--bad-encoding", action="append")
    ap.add_argument("--wrong-size", action="append")
    ap.add_argument("--stop", action="append")
    ap.add_argument("--tf-from", action="append")
    ap.add_argument("--map-tf-until", type=int, default=1 << 30)
    ap.add_argument("--map-tf-gap", default="", help="FIRST:LAST frames without /tf")
    ap.add_argument("--cam-offset-ms", type=float, default=0.0)
    ap.add_argument(
        "--cycle",
        type=int,
        default=0,
        help="reuse the encoded images of frame i %% N (0: every frame new); keeps the "
        "publisher cheap at full resolution",
    )
    ap.add_argument("--log", default="")
    args = ap.parse_args(argv)
    rig, cams = make_rig(args.scale)
    corrupt, bad_enc, wrong = _ranges(args.corrupt), _ranges(args.bad_encoding), _ranges(args.wrong_size)
    stop = {c: r[0][0] for c, r in _ranges(args.stop).items()}
    tf_from = {c: r[0][0] for c, r in _ranges(args.tf_from).items()}
    gap = [int(v) for v in args.map_tf_gap.split(":")] if args.map_tf_gap else [-1, -1]
    statics_sent = set()
    cache: dict = {}

    def send_frame(i):
        nonlocal statics_sent
        stamp = ns_to_time(stamp_ns(i, args.rate))
        statics = {LIDAR_FRAME} | {c for c in cams if tf_from.get(c, 0) <= i}
        if statics != statics_sent:
            tfs = [transform_msg(BASE_FRAME, LIDAR_FRAME, rig.lidar2ego, stamp)]
            tfs += [
                transform_msg(BASE_FRAME, c, rig.cam2ego[k], stamp)
                for k, c in enumerate(cams)
                if c in statics
            ]
            pubs.tf_static.publish(TFMessage(transforms=tfs))
            statics_sent = statics
        if i <= args.map_tf_until and not gap[0] <= i <= gap[1]:
            ego = np.eye(4)
            ego[0, 3] = args.speed * i / args.rate
            pubs.tf.publish(TFMessage(transforms=[transform_msg(MAP_FRAME, BASE_FRAME, ego, stamp)]))
        sent = []
        for k, c in enumerate(cams):
            if c in stop and i >= stop[c]:
                continue
            info = camera_info(rig.width, rig.height, rig.intrinsics[k])
            cam_stamp = ns_to_time(stamp_ns(i, args.rate) + int(k * args.cam_offset_ms * 1e6))
            info.header.stamp, info.header.frame_id = cam_stamp, c
            pubs.infos[c].publish(info)
            content = i % args.cycle if args.cycle else i
            if (k, content) not in cache:
                img = frame_image(k, content, rig.width, rig.height)
                if _active(wrong, c, i):
                    img = np.ascontiguousarray(img[::2, ::2])
                payload = encode_raw_fields(img, args.raw) if args.raw else encode_compressed(img, "jpeg", 90)
                if args.cycle and not _active(wrong, c, i):
                    cache[(k, content)] = payload
            else:
                payload = cache[(k, content)]
            if args.raw:
                fields = dict(payload)
                if _active(bad_enc, c, i):
                    fields.update(
                        encoding="16UC1",
                        step=fields["width"] * 2,
                        data=fields["data"][: fields["width"] * 2 * fields["height"]],
                    )
                msg = Image(**fields)
            else:
                data = payload
                if _active(corrupt, c, i):
                    data = b"\xff\xd8\xff\xe0" + bytes(len(data) // 2)
                msg = CompressedImage(format="jpeg", data=data)
            msg.header.stamp, msg.header.frame_id = cam_stamp, c
            pubs.images[c].publish(msg)
            sent.append(c)
        return {"i": i, "stamp_ns": stamp_ns(i, args.rate), "cams": sent}

    with helper_node("test_camera_publisher") as node:
        pubs = create_rig_publishers(node, cams, compressed=not args.raw)
        run_paced(node, pubs.images.values(), args.frames, args.rate, send_frame, args.log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
