"""A one-item mailbox between the executor thread and the inference worker: the latest-frame policy.

The executor thread :meth:`~LatestSlot.put` s each completed frame set; a set still waiting is
replaced and handed back (the node counts it as dropped and cancels its decodes). The one worker
:meth:`~LatestSlot.take` s the waiting item, blocking until there is one; :meth:`~LatestSlot.close`
wakes it with ``None`` (deactivate) and hands back what was still waiting. No ROS, no torch.
"""

from __future__ import annotations

import threading


class LatestSlot:
    """At most one waiting item; a newer one replaces it (thread-safe; one producer, one consumer)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._closed = False

    def open(self) -> None:
        """Accept items again after :meth:`close` (activate)."""
        with self._cond:
            self._closed = False

    def put(self, item):
        """Store ``item`` (not None) for the worker; returns the item it replaced, else None (a
        closed slot takes nothing: ``item`` itself comes back)."""
        with self._cond:
            if self._closed:
                return item
            replaced, self._item = self._item, item
            self._cond.notify()
            return replaced

    def take(self, poll_s: float = 0.5):
        """The waiting item (the slot is then empty), blocking until there is one; None once
        closed. ``poll_s``: the longest single wait, so that a missed wake-up costs at most that."""
        with self._cond:
            while self._item is None and not self._closed:
                self._cond.wait(timeout=poll_s)
            if self._closed:
                return None
            item, self._item = self._item, None
            return item

    def close(self):
        """Wake the worker with None and empty the slot; returns the item that was waiting."""
        with self._cond:
            self._closed = True
            left, self._item = self._item, None
            self._cond.notify_all()
            return left

    @property
    def waiting(self) -> bool:
        with self._cond:
            return self._item is not None
