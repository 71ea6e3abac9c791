"""Test/benchmark helper process (``python -m maptr_ros.testing.map_listener``): records /map/elements, /map/markers and /diagnostics as JSON lines.

One line per message: ``{"topic", "t" (receive wall time), "stamp_ns", "frame_id", ...}``; elements
carry class ids/names, scores and points, markers their actions/types/namespaces/point counts,
diagnostics the key-values of every status. Runs until SIGTERM / SIGINT or ``--duration`` s.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from maptr_msgs.msg import MapElementArray
from visualization_msgs.msg import MarkerArray

from maptr_ros.ros.convert import time_to_ns
from maptr_ros.ros.diagnostics import diagnostics_to_dict
from maptr_ros.testing.helper_node import helper_node
from maptr_ros.vocabulary import ELEMENTS_TOPIC, MARKERS_TOPIC


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--points", action="store_true", help="also record element points")
    ap.add_argument("--ns", default="", help="namespace of the map outputs (e.g. /perception)")
    ap.add_argument(
        "--diagnostics-only",
        action="store_true",
        help="subscribe to /diagnostics only (nobody listens to the map)",
    )
    args = ap.parse_args(argv)
    with helper_node("test_map_listener") as node, open(args.out, "w") as out:

        def write(rec):
            rec["t"] = time.time()
            out.write(json.dumps(rec) + "\n")
            out.flush()

        def on_elements(m):
            rec = {
                "topic": "elements",
                "stamp_ns": time_to_ns(m.header.stamp),
                "frame_id": m.header.frame_id,
                "model_name": m.model_name,
                "class_names": list(m.class_names),
                "class_ids": [e.class_id for e in m.elements],
                "names": [e.class_name for e in m.elements],
                "scores": [e.score for e in m.elements],
                "closed": [e.closed for e in m.elements],
                "n_points": [len(e.points) for e in m.elements],
            }
            if args.points:
                rec["points"] = [[[p.x, p.y, p.z] for p in e.points] for e in m.elements]
                rec["observed_area"] = [[p.x, p.y, p.z] for p in m.observed_area.points]
            write(rec)

        def on_markers(m):
            write(
                {
                    "topic": "markers",
                    "stamps_ns": [time_to_ns(k.header.stamp) for k in m.markers],
                    "frame_ids": sorted({k.header.frame_id for k in m.markers}),
                    "actions": [k.action for k in m.markers],
                    "types": [k.type for k in m.markers],
                    "ns": [k.ns for k in m.markers],
                    "n_points": [len(k.points) for k in m.markers],
                }
            )

        def on_diag(m):
            write({"topic": "diagnostics", "status": diagnostics_to_dict(m)})

        if not args.diagnostics_only:
            node.create_subscription(MapElementArray, f"{args.ns}/{ELEMENTS_TOPIC}", on_elements, 10)
            node.create_subscription(MarkerArray, f"{args.ns}/{MARKERS_TOPIC}", on_markers, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
