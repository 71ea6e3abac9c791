"""Counters, rates and per-stage latencies of the map node, and their ``/diagnostics`` message.

:class:`NodeStats` is plain Python (thread-safe: the executor thread counts inputs, the worker
thread counts inference); :func:`stats_to_msg` turns a snapshot into a
``diagnostic_msgs/DiagnosticArray`` with three statuses: ``<name>: inputs`` (rates per camera,
sets complete / incomplete / missing per camera, whether ego motion is compensated, persistent
notes such as a lidar frame on tf away from the model's), ``<name>: inference`` (latency per
stage, outputs, dropped and skipped sets; OK "idle" while nobody subscribes, by design) and
``<name>: faults`` (count per fault kind, the count within the fault window and the last message
of each; WARN only while a fault happened within the window, so one bad JPEG does not leave the
node in WARN for ever).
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

    def __init__(self, cameras, window: int = 100, fault_window_s: float = 10.0):
        self.cameras = list(cameras)
        self.fault_window_s = float(fault_window_s)
        self._fault_times: collections.deque = collections.deque()  # (monotonic time, kind)
        self.notes: dict = {}  # key -> persistent warning
        self.values: dict = {}  # key -> state shown on the inputs status (motion compensation)
        self.idle = False  # the latest set was skipped: nobody subscribes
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
            self._fault_times.append((time.monotonic(), kind))

    def set_note(self, key: str, message: str | None) -> None:
        """A persistent warning (None clears it)."""
        with self._lock:
            if message:
                self.notes[key] = message
            else:
                self.notes.pop(key, None)

    def set_value(self, key: str, value: str) -> None:
        with self._lock:
            self.values[key] = value

    def set_idle(self, idle: bool) -> None:
        with self._lock:
            self.idle = bool(idle)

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
            while self._fault_times and self._fault_times[0][0] < now - self.fault_window_s:
                self._fault_times.popleft()
            recent = collections.Counter(kind for _, kind in self._fault_times)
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
                recent_faults=dict(recent),
                fault_window_s=self.fault_window_s,
                notes=dict(self.notes),
                values=dict(self.values),
                idle=self.idle,
            )


def hardware_id(model_name: str, cameras) -> str:
    """The ``hardware_id`` of the node's statuses: the model and the camera rig it runs on."""
    return f"model {model_name} on cameras {', '.join(cameras)}"


def stats_to_msg(snap: dict, name: str, stamp, hardware_id: str = ""):
    """Snapshot from :meth:`NodeStats.snapshot` -> ``diagnostic_msgs/DiagnosticArray``
    (``hardware_id``: see :func:`hardware_id`)."""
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
    inputs += [kv(k, v) for k, v in sorted(snap.get("values", {}).items())]
    notes = snap.get("notes", {})
    inputs += [kv(DiagKey.note(k), v) for k, v in sorted(notes.items())]
    dead = [c for c, r in snap["rates"].items() if r == 0.0]
    if snap["waiting_for"]:
        in_level, in_msg = warn, "waiting for " + ", ".join(snap["waiting_for"])
    elif dead:
        in_level, in_msg = warn, "no frames from " + ", ".join(dead)
    elif notes:
        in_level, in_msg = warn, "; ".join(v for _, v in sorted(notes.items()))
    else:
        in_level, in_msg = ok, "all cameras streaming"

    counts = snap["counts"]
    inf = [kv(DiagKey.OUTPUT_HZ, snap["output_hz"])]
    inf += [kv(k, counts.get(k, 0)) for k in DiagKey.COUNTERS]
    for stage, (mean, peak) in sorted(snap["stages"].items()):
        inf += [kv(DiagKey.latency(stage), mean), kv(DiagKey.latency_max(stage), peak)]
    if snap["output_hz"] > 0:
        inf_level, inf_msg = ok, f"publishing at {snap['output_hz']:.1f} Hz"
    elif snap.get("idle"):
        inf_level, inf_msg = ok, "idle: nobody subscribes to the map outputs"
    else:
        inf_level, inf_msg = warn, "no output"

    faults, recent = snap["faults"], snap.get("recent_faults", snap["faults"])
    window = snap.get("fault_window_s", 0.0)
    fault_kv = [kv(k, faults.get(k, 0)) for k in FAULT_KINDS]
    fault_kv += [kv(DiagKey.recent(k), recent.get(k, 0)) for k in FAULT_KINDS]
    fault_kv += [kv(DiagKey.FAULT_WINDOW_S, float(window))]
    fault_kv += [kv(DiagKey.last_fault(k), m) for k, m in sorted(snap["last_fault"].items())]
    total, n_recent = sum(faults.values()), sum(recent.values())
    if not total:
        fault_msg = "no faults"
    elif n_recent:
        fault_msg = (
            "; ".join(f"{k}: {n}" for k, n in sorted(recent.items()) if n) + f" in the last {window:g} s"
        )
    else:
        fault_msg = f"no faults in the last {window:g} s ({total} before)"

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
            level=warn if n_recent else ok,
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
