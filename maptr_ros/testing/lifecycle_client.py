"""Test helper process: drive a lifecycle node through its services, one JSON line per step.

    python -m maptr_ros.testing.lifecycle_client --node map_node get configure activate deactivate cleanup shutdown

``get`` prints the current state; a transition label (or ``id:N``, a transition id without a
label) calls ``<node>/change_state`` and then prints ``{"step", "success", "state"}``. What
``ros2 lifecycle set`` does, without ros2cli (not on PyPI).
"""

from __future__ import annotations

import argparse
import json
import sys

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

from maptr_ros.testing.helper_node import call_service, helper_node


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--node", default="map_node")
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("steps", nargs="+")
    args = ap.parse_args(argv)
    with helper_node("test_lifecycle_client", quiet_stop=False) as node:
        get_state = node.create_client(GetState, f"/{args.node}/get_state")
        change_state = node.create_client(ChangeState, f"/{args.node}/change_state")
        for step in args.steps:
            rec = {"step": step}
            if step != "get":
                # "id:N": by transition id only (as launch's / nav2's lifecycle managers call it)
                t = Transition(id=int(step[3:])) if step.startswith("id:") else Transition(label=step)
                resp = call_service(node, change_state, ChangeState.Request(transition=t), args.timeout)
                rec["success"] = bool(resp.success)
            rec["state"] = call_service(node, get_state, GetState.Request(), args.timeout).current_state.label
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
