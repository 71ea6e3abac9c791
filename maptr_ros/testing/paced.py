"""The frame loop of the publishing test helpers: wait for the subscribers, then one frame every
``1 / rate`` s, each logged as a JSON line."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from contextlib import nullcontext

import rclpy


def run_paced(
    node,
    publishers: Iterable,
    frames: int,
    rate: float,
    send_frame: Callable[[int], dict],
    log_path: str = "",
    start: Callable[[], None] | None = None,
) -> None:
    """Spin ``node`` until every one of ``publishers`` has a subscriber, call ``start()`` (once),
    then ``send_frame(i)`` for i in 0..frames-1, frame i due ``i / rate`` s after the first.

    ``send_frame`` publishes frame i and returns its log record; with ``log_path`` the record plus
    ``"t"`` (wall time after the frame was sent) is written there as one JSON line, flushed. The log
    file is created before the wait. A frame that runs late is followed at once by the next.
    """
    publishers = list(publishers)
    with open(log_path, "w") if log_path else nullcontext() as log:
        while not all(p.get_subscription_count() for p in publishers):
            rclpy.spin_once(node, timeout_sec=0.05)
        if start is not None:
            start()
        t_start = time.monotonic()
        for i in range(frames):
            record = send_frame(i)
            if log:
                log.write(json.dumps({**record, "t": time.time()}) + "\n")
                log.flush()
            rclpy.spin_once(node, timeout_sec=0.0)
            delay = t_start + (i + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
