"""The ROS node of a test helper process (``python -m maptr_ros.testing.<helper>``): its life from
``rclpy.init`` to shutdown, and a blocking service call."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import ExternalShutdownException


@contextmanager
def helper_node(
    name: str, namespace: str = "", init_args: list | None = None, quiet_stop: bool = True
) -> Iterator:
    """``rclpy.init(args=init_args)`` and a node called ``name`` (in ``namespace``, default ``/``);
    on leaving the block the node is destroyed and rclpy shut down.

    With ``quiet_stop`` a Ctrl-C or SIGTERM (``KeyboardInterrupt`` / ``ExternalShutdownException``)
    ends the block like its last line: the helper exits 0 without a traceback.
    """
    rclpy.init(args=init_args)
    node = rclpy.create_node(name, namespace=namespace or "/")
    try:
        yield node
    except (KeyboardInterrupt, ExternalShutdownException):
        if not quiet_stop:
            raise
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def call_service(node, client, request, timeout: float):
    """``client``'s response to ``request``, waiting at most ``timeout`` s for the service and again
    for the answer; SystemExit naming the service otherwise."""
    if not client.wait_for_service(timeout_sec=timeout):
        raise SystemExit(f"service {client.srv_name} not available after {timeout} s")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise SystemExit(f"service {client.srv_name} did not answer within {timeout} s")
    return future.result()
