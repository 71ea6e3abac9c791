"""Test/benchmark helper process (``python -m maptr_ros.testing.fault_publisher``): synthetic camera
frames at a fixed rate with input faults injected at chosen frames (the node-reliability tests and
``bench/soak.py``).

Per frame i at ``--rate`` Hz: a JPEG ``CompressedImage`` and a ``CameraInfo`` per camera, ``map ->
base_link`` on /tf (driving forward at ``--speed``), and once ``base_link -> lidar_top / <camera>``
on /tf_static (transient local). Frame 0 starts once every image topic has a subscriber. Faults
(``--fault KIND@FRAME``, repeatable; see :data:`FAULTS`) change what is sent at that frame; every
frame is logged to ``--log`` as ``{"i", "stamp_ns", "t", "fault"}`` (``stamp_ns``: the stamp the
frame's images carry, so a clock step back shows; ``t``: wall time after the frame was sent).
Runs until ``--frames`` frames are out or SIGTERM / SIGINT.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from sensor_msgs.msg import CompressedImage
from tf2_msgs.msg import TFMessage

from maptr_ros.ros.convert import ns_to_time
from maptr_ros.ros.image_codec import ImageDecodeError, decode_compressed, encode_compressed
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.testing.helper_node import helper_node
from maptr_ros.testing.paced import run_paced
from maptr_ros.testing.rig_topics import camera_info, create_rig_publishers, transform_msg

HOUR_NS = 3_600 * 1_000_000_000

FAULTS = {
    "corrupt_jpeg": "cam_front_left's JPEG with 3 bytes inverted (damage libjpeg notices)",
    "future_image": "cam_back's image stamped one hour ahead",
    "future_set": "every camera's image stamped one hour ahead (a whole frame set from a wrong clock)",
    "clock_back": "the stamps step back (a bag played again) to --step-back-s before the earliest one sent",
    "future_tf": "one extra map -> base_link on /tf stamped one hour ahead",
    "bad_quat": "this frame's map -> base_link has a quaternion of norm 0.58",
    "nan_info": "cam_front's camera_info has NaN in K",
}


def corrupt_jpeg(data: bytes) -> bytes:
    """``data`` with 3 bytes of its entropy-coded part inverted, chosen so that libjpeg notices
    (deterministic: the first seed whose damage the strict decoder refuses)."""
    for seed in range(1000):
        rng = np.random.default_rng(seed)
        bad = bytearray(data)
        for pos in rng.integers(len(data) // 3, len(data) - 10, 3):
            bad[pos] ^= 0xFF
        try:
            decode_compressed("jpeg", bytes(bad))
        except ImageDecodeError:
            return bytes(bad)
    raise RuntimeError("no detectable 3-byte damage found")


def parse_faults(items) -> dict:
    """``["future_image@30", ...]`` -> {frame: kind}; ValueError naming a bad item."""
    out = {}
    for item in items or []:
        kind, _, frame = item.partition("@")
        if kind not in FAULTS or not frame.isdigit():
            raise ValueError(f"bad --fault '{item}': KIND@FRAME with KIND one of {', '.join(FAULTS)}")
        out[int(frame)] = kind
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=12.0)
    ap.add_argument("--frames", type=int, default=1 << 30)
    ap.add_argument("--scale", type=float, default=0.2, help="image size / 1600x900")
    ap.add_argument("--speed", type=float, default=5.0, help="ego speed on /tf, m/s")
    ap.add_argument("--cycle", type=int, default=24, help="reuse the JPEGs of frame i %% N (cheap publisher)")
    ap.add_argument("--fault", action="append", help="KIND@FRAME; kinds: " + ", ".join(FAULTS))
    ap.add_argument("--step-back-s", type=float, default=30.0, help="clock_back: how far back")
    ap.add_argument("--log", default="")
    args = ap.parse_args(argv)
    faults = parse_faults(args.fault)
    rig, cams = make_rig(args.scale)
    jpegs: dict = {}
    offset_ns = 0  # grows negative at each clock_back
    earliest_ns = stamp_ns(0, args.rate)

    def send_statics():
        t0 = ns_to_time(stamp_ns(0, args.rate))
        tfs = [transform_msg("base_link", "lidar_top", rig.lidar2ego, t0)]
        tfs += [transform_msg("base_link", c, rig.cam2ego[k], t0) for k, c in enumerate(cams)]
        pubs.tf_static.publish(TFMessage(transforms=tfs))

    def send_frame(i):
        nonlocal offset_ns, earliest_ns
        fault = faults.get(i)
        if fault == "clock_back":  # to a timeline no stamp of which was sent before
            run_ns = int(args.frames * 1e9 / args.rate) if args.frames < 1 << 30 else 0
            back_to = earliest_ns - int(args.step_back_s * 1e9) - run_ns
            offset_ns = back_to - stamp_ns(i, args.rate)
        s_ns = stamp_ns(i, args.rate) + offset_ns
        earliest_ns = min(earliest_ns, s_ns)
        stamp = ns_to_time(s_ns)
        ego = np.eye(4)
        ego[0, 3] = args.speed * i / args.rate
        scale = 0.58 if fault == "bad_quat" else 1.0
        pubs.tf.publish(TFMessage(transforms=[transform_msg("map", "base_link", ego, stamp, scale)]))
        if fault == "future_tf":
            far = ns_to_time(s_ns + HOUR_NS)
            pubs.tf.publish(TFMessage(transforms=[transform_msg("map", "base_link", ego, far)]))
        for k, c in enumerate(cams):
            k_mat = np.array(rig.intrinsics[k], dtype=np.float64)
            if fault == "nan_info" and c == "cam_front":
                k_mat[0, 0] = float("nan")
            info = camera_info(rig.width, rig.height, k_mat)
            info.header.stamp, info.header.frame_id = stamp, c
            pubs.infos[c].publish(info)
            key = (k, i % args.cycle if args.cycle else i)
            if key not in jpegs:
                jpegs[key] = encode_compressed(frame_image(k, key[1], rig.width, rig.height), "jpeg", 90)
            data = jpegs[key]
            img_stamp = stamp
            if fault == "corrupt_jpeg" and c == "cam_front_left":
                data = corrupt_jpeg(data)
            if (fault == "future_image" and c == "cam_back") or fault == "future_set":
                img_stamp = ns_to_time(s_ns + HOUR_NS)
            msg = CompressedImage(format="jpeg", data=data)
            msg.header.stamp, msg.header.frame_id = img_stamp, c
            pubs.images[c].publish(msg)
        return {"i": i, "stamp_ns": s_ns, "fault": fault}

    with helper_node("test_fault_publisher") as node:
        pubs = create_rig_publishers(node, cams, compressed=True)
        run_paced(
            node, pubs.images.values(), args.frames, args.rate, send_frame, args.log, start=send_statics
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
