"""Counters, rates and per-stage latencies of the map node, and their ``/diagnostics`` message.

:class:`NodeStats` is plain Python (thread-safe: the executor thread counts inputs, the worker
thread counts inference); :func:`stats_to_msg` turns a snapshot into a
``diagnostic_msgs/DiagnosticArray`` with three statuses: ``<name>: inputs`` (rates per camera,
sets complete / incomplete / missing per camera), ``<name>: inference`` (latency per stage,
outputs, dropped and skipped sets) and ``<name>: faults`` (count per fault kind and the last
message of each).
"""

from __future__ import annotations

import collections
import threading
import time

import numpy as np

from maptr_ros.vocabulary import FAULT_KINDS, DiagKey


class _Rate:
    """Events per second over a sliding window."""

    def __init__(self, window_s: float = 5.0):
        self.window = window_s
        self.times: collections.deque = collections.deque()

    def tick(self, now: float) -> None:
        self.times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self.times and self.times[0] < now - self.window:
            self.times.popleft()

    def hz(self, now: float) -> float:
        self._trim(now)
        if len(self.times) < 2:
            return 0.0
        span = max(now - self.times[0], self.times[-1] - self.times[0])
        return (len(self.times) - 1) / span if span > 0 else 0.0


class NodeStats:
    """Everything the map node reports. All methods are thread-safe."""

    def __init__(self, cameras, window: int = 100):
        self.cameras = list(cameras)
        self._lock = threading.Lock()
        self._rates = {c: _Rate() for c in self.cameras}
        self._out_rate = _Rate()
        self._stages: dict = collections.defaultdict(lambda: collections.deque(maxlen=window))
        self.counts = collections.Counter()  # published, dropped, no_subscribers, waiting, ...
        self.faults = collections.Counter()  # kind -> count
        self.last_fault: dict = {}  # kind -> message
        self.waiting_for: list = []  # what the node still waits for ([] = ready)
        self.sync: dict = {}  # snapshot of CameraSync stats

    def frame(self, camera: str) -> None:
        with self._lock:
            self._rates[camera].tick(time.monotonic())

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    def fault(self, kind: str, message: str) -> None:
        with self._lock:
            self.faults[kind] += 1
            self.last_fault[kind] = message

    def stage(self, name: str, seconds: float) -> None:
        with self._lock:
            self._stages[name].append(float(seconds))

    def last(self, stage: str) -> float:
        """The latest value (seconds) of a stage, 0 if none yet."""
        with self._lock:
            values = self._stages.get(stage)
            return values[-1] if values else 0.0

    def published(self) -> None:
        with self._lock:
            self.counts[DiagKey.PUBLISHED] += 1
            self._out_rate.tick(time.monotonic())

    def set_waiting(self, items) -> None:
        with self._lock:
            self.waiting_for = list(items)

    def set_sync(self, sync_stats) -> None:
        with self._lock:
            self.sync = dict(
                complete=sync_stats.complete,
                incomplete=sync_stats.incomplete,
                missing=dict(sync_stats.missing),
                frames=dict(sync_stats.frames),
                out_of_order=sync_stats.out_of_order,
            )

    def snapshot(self) -> dict:
        """A consistent copy: rates (Hz), stage latencies (mean / max ms), counters, faults."""
        now = time.monotonic()
        with self._lock:
            stages = {
                k: (1000 * float(np.mean(v)), 1000 * float(np.max(v))) for k, v in self._stages.items() if v
            }
            return dict(
                rates={c: r.hz(now) for c, r in self._rates.items()},
                output_hz=self._out_rate.hz(now),
                stages=stages,
                counts=dict(self.counts),
                faults=dict(self.faults),
                last_fault=dict(self.last_fault),
                waiting_for=list(self.waiting_for),
                sync=dict(self.sync),
            )


def stats_to_msg(snap: dict, name: str, stamp, hardware_id: str = "maptr_ros"):
    """Snapshot from :meth:`NodeStats.snapshot` -> ``diagnostic_msgs/DiagnosticArray``."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import Header

    def kv(key, value):
        return KeyValue(key=str(key), value=f"{value:.2f}" if isinstance(value, float) else str(value))

    ok, warn = DiagnosticStatus.OK, DiagnosticStatus.WARN
    sync = snap["sync"]
    inputs = [kv(DiagKey.rate(c), r) for c, r in snap["rates"].items()]
    inputs += [
        kv(DiagKey.SETS_COMPLETE, sync.get("complete", 0)),
        kv(DiagKey.SETS_INCOMPLETE, sync.get("incomplete", 0)),
        kv(DiagKey.OUT_OF_ORDER, sync.get("out_of_order", 0)),
    ]
    inputs += [kv(DiagKey.missing(c), n) for c, n in sorted(sync.get("missing", {}).items())]
    inputs += [kv(DiagKey.WAITING_FOR, ", ".join(snap["waiting_for"]))]
    dead = [c for c, r in snap["rates"].items() if r == 0.0]
    if snap["waiting_for"]:
        in_level, in_msg = warn, "waiting for " + ", ".join(snap["waiting_for"])
    elif dead:
        in_level, in_msg = warn, "no frames from " + ", ".join(dead)
    else:
        in_level, in_msg = ok, "all cameras streaming"

    counts = snap["counts"]
    inf = [kv(DiagKey.OUTPUT_HZ, snap["output_hz"])]
    inf += [kv(k, counts.get(k, 0)) for k in DiagKey.COUNTERS]
    for stage, (mean, peak) in sorted(snap["stages"].items()):
        inf += [kv(DiagKey.latency(stage), mean), kv(DiagKey.latency_max(stage), peak)]
    inf_level = ok if snap["output_hz"] > 0 else warn
    inf_msg = f"publishing at {snap['output_hz']:.1f} Hz" if inf_level == ok else "no output"

    faults = snap["faults"]
    fault_kv = [kv(k, faults.get(k, 0)) for k in FAULT_KINDS]
    fault_kv += [kv(DiagKey.last_fault(k), m) for k, m in sorted(snap["last_fault"].items())]
    total = sum(faults.values())
    fault_msg = "no faults" if not total else "; ".join(f"{k}: {n}" for k, n in sorted(faults.items()) if n)

    arr = DiagnosticArray(header=Header(stamp=stamp))
    arr.status = [
        DiagnosticStatus(
            level=in_level,
            name=DiagKey.status_name(name, DiagKey.INPUTS),
            message=in_msg,
            hardware_id=hardware_id,
            values=inputs,
        ),
        DiagnosticStatus(
            level=inf_level,
            name=DiagKey.status_name(name, DiagKey.INFERENCE),
            message=inf_msg,
            hardware_id=hardware_id,
            values=inf,
        ),
        DiagnosticStatus(
            level=warn if total else ok,
            name=DiagKey.status_name(name, DiagKey.FAULTS),
            message=fault_msg,
            hardware_id=hardware_id,
            values=fault_kv,
        ),
    ]
    return arr


def diagnostics_to_dict(msg) -> dict:
    """``DiagnosticArray`` -> {status name: {"level", "message", key: value...}} (for consumers/tests)."""
    out = {}
    for st in msg.status:
        d = {kv.key: kv.value for kv in st.values}
        d["level"] = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
        d["message"] = st.message
        out[st.name] = d
    return out
