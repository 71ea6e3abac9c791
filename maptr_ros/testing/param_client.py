"""Test helper process: set and describe a node's parameters through its services, one JSON line each.

    python -m maptr_ros.testing.param_client --node /perception/map_node set score_threshold.divider:=1.0
    python -m maptr_ros.testing.param_client --node /perception/map_node describe cameras lidar_pose

``set NAME:=VALUE`` (the value parsed as ``-p`` parses it) calls ``<node>/set_parameters`` and prints
``{"set", "successful", "reason"}``; ``describe NAME...`` calls ``<node>/describe_parameters`` and
prints ``{"describe", "type", "description", "read_only", "additional_constraints"}`` per name.
What ``ros2 param set`` / ``describe`` do, without ros2cli (not on PyPI).
"""

from __future__ import annotations

import argparse
import json
import sys

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import DescribeParameters, SetParameters
from rclpy.parameter import get_parameter_value

from maptr_ros.testing.helper_node import call_service, helper_node


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--node", required=True, help="fully qualified node name")
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("command", choices=["set", "describe"])
    ap.add_argument("items", nargs="+")
    args = ap.parse_args(argv)
    with helper_node("test_param_client", init_args=[], quiet_stop=False) as node:
        if args.command == "set":
            client = node.create_client(SetParameters, f"{args.node}/set_parameters")
            for item in args.items:
                name, _, value = item.partition(":=")
                req = SetParameters.Request(
                    parameters=[ParameterMsg(name=name, value=get_parameter_value(value))]
                )
                (result,) = call_service(node, client, req, args.timeout).results
                rec = {"set": name, "successful": bool(result.successful), "reason": result.reason}
                print(json.dumps(rec), flush=True)
        else:
            client = node.create_client(DescribeParameters, f"{args.node}/describe_parameters")
            resp = call_service(
                node, client, DescribeParameters.Request(names=list(args.items)), args.timeout
            )
            for d in resp.descriptors:
                rec = {
                    "describe": d.name,
                    "type": int(d.type),
                    "description": d.description,
                    "read_only": bool(d.read_only),
                    "additional_constraints": d.additional_constraints,
                }
                print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
