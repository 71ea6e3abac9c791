"""ROS 2 shell around :mod:`maptr_ros.pipeline` (node, transforms, sync, messages, diagnostics).

Started as the ``map_node`` executable (``ros2 run maptr_ros map_node``), this package's import is
the first thing that runs of ours: a Ctrl-C while the node's imports load (seconds on a busy
machine: rclpy, scipy, the message packages) then ends the process with one line and code 0
instead of a traceback. :func:`maptr_ros.ros.map_node.main` hands SIGINT back to Python and rclpy
before it starts the node. Imported by anything else, nothing happens.
"""

import os as _os
import signal as _signal
import sys as _sys
import threading as _threading


def _interrupted_during_start_up(signum, frame):
    # Ends the process at once: an exception raised here can land inside a C extension's
    # initialisation (rclpy's pybind11 module), which turns it into an ImportError and a traceback.
    print("map_node: interrupted during start-up", file=_sys.stderr, flush=True)
    _sys.stdout.flush()
    _os._exit(0)


if (
    _sys.argv
    and _sys.argv[0].endswith("map_node")
    and _threading.current_thread() is _threading.main_thread()
):
    _signal.signal(_signal.SIGINT, _interrupted_during_start_up)
