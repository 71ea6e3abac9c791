"""Run one measurement in a fresh forked process (its own peak-memory counter, no state left over
from the previous measurement): what the memory benchmarks share."""

from __future__ import annotations

import multiprocessing as mp


def run_forked(target, *args):
    """``target(*args, queue)`` in a forked child; returns the one value it puts on ``queue``."""
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    result = queue.get()
    proc.join()
    return result
