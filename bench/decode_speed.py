"""Cost of the node's strict JPEG decode (every damage libjpeg notices is an error) next to plain
OpenCV ``imdecode`` on the same 1600x900 frame, full size and at 1/4 (the reduced decode).

    .venv/bin/python bench/decode_speed.py [--trials 7]

Each number is the best of ``--trials`` timings (other processes only ever slow a run down).
Target: the strict decode costs at most 1.5x OpenCV's. Numbers are printed, not asserted.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from machine import print_machine

from maptr_ros.ros.image_codec import decode_compressed, encode_compressed
from maptr_ros.testing.frames import frame_image


def best_seconds(fn, trials: int) -> float:
    best = float("inf")
    for _ in range(trials):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=7)
    args = ap.parse_args(argv)
    print_machine()
    data = encode_compressed(frame_image(1, 3, 1600, 900), "jpeg", 90)
    buf = np.frombuffer(data, np.uint8)
    print(f"JPEG 1600x900 quality 90, {len(data)} bytes; best of {args.trials}")
    for reduction, flag in ((1, cv2.IMREAD_COLOR), (4, cv2.IMREAD_REDUCED_COLOR_4)):
        ours = best_seconds(lambda r=reduction: decode_compressed("jpeg", data, r), args.trials)
        theirs = best_seconds(lambda f=flag: cv2.imdecode(buf, f), args.trials)
        verdict = "ok" if ours <= 1.5 * theirs + 1e-3 else "OVER"
        print(
            f"1/{reduction}: strict {ours * 1e3:.2f} ms, OpenCV {theirs * 1e3:.2f} ms, "
            f"ratio {ours / theirs:.2f} (target <= 1.5: {verdict})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
