"""Live replay: play a bag into the map node through real DDS and record what it publishes (the
``maptr-replay`` tool; ``--offline`` runs :mod:`maptr_ros.bag.offline` instead).

Live mode (default): every input topic of the bag (cameras, camera_info, ``/tf``, ``/tf_static``)
is published at its recorded time, scaled by ``--rate``, between ``--start`` and ``--stop``
seconds; the node's ``/map/elements``, ``/map/markers`` and ``/diagnostics`` are recorded into
the output bag with their receive time. ``--start-node`` starts ``map_node`` itself (resolved
through the ament index like ``ros2 run``) in a local-only DDS environment on a domain of its own;
without it a running node on the current ``ROS_DOMAIN_ID`` is used.

``--offline`` runs the node's pipeline in-process over every frame set instead
(:mod:`maptr_ros.bag.offline`): deterministic, nothing dropped, same output bag layout.

The output bag also holds ``/map/gt``, ``/tf``, ``/tf_static`` and the camera_info topics (at the
wall time they were played) and, per published image, a ``std_msgs/Header`` on
``/replay/published`` (stamp = the image's stamp, frame_id = its topic, log time = the moment it
was sent), from which ``maptr-score-bag`` computes latencies and drops. Its ``metadata.yaml``
``custom_data`` names the input bag (``maptr.input_bag``), the replay settings, the outcome
(``maptr.status``) and the damage found in the input bag (``maptr.input_problems``).

Only the types the node consumes are played (images, camera_info, tf), through a fixed table of
their rclpy classes; other topics are skipped with a warning. No module is ever imported by a name
taken from a bag.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from . import messages as M
from . import topics as T
from .inputs import IMAGE_TYPES, input_topics
from .io import BagReader, BagWriter
from .offline import replay_params
from .remap import Adapter
from .replay_options import (
    ReplayOptions,
    camera_topics,
    copied_topics,
    custom_data,
    dds_settings,
    in_namespace,
    node_image_topic,
    outcome_data,
    played_window,
)
from .typestore import ELEMENT_ARRAY, LANE_ARRAY, OCCUPANCY_GRID

RECORDED = {
    T.ELEMENTS: ELEMENT_ARRAY,
    T.MARKERS: M.MARKER_ARRAY,
    T.LANES: LANE_ARRAY,
    T.DRIVABLE: OCCUPANCY_GRID,
    T.DIAGNOSTICS: M.DIAGNOSTIC_ARRAY,
}
PLAYED_TYPES = (M.COMPRESSED_IMAGE, M.IMAGE, M.CAMERA_INFO, M.TF_MESSAGE)
"""Message types the replay publishes (what the node consumes)."""


def node_argv(opt: ReplayOptions) -> list[str]:
    """``ros2 run maptr_ros map_node`` with the replay's parameters."""
    from maptr_ros.ros_process import ros2_run_argv

    args = ["--ros-args"]
    params_file = opt.params_file or (str(T.node_config_path()) if T.node_config_path().is_file() else None)
    if params_file:
        args += ["--params-file", params_file]
    if opt.model_file:
        args += ["-p", f"model_file:={opt.model_file}"]
    if opt.namespace:
        args += ["-r", f"__ns:={in_namespace(opt.namespace, '')}"]
    for item in opt.node_params:
        args += ["-p", item]
    return ros2_run_argv("maptr_ros", "map_node", *args)


def _msg_classes() -> dict:
    """rclpy message classes of the played and recorded types (a fixed table, nothing looked up by
    a name read from a bag)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from maptr_msgs.msg import LaneArray, MapElementArray
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    return {
        M.COMPRESSED_IMAGE: CompressedImage,
        M.IMAGE: Image,
        M.CAMERA_INFO: CameraInfo,
        M.TF_MESSAGE: TFMessage,
        ELEMENT_ARRAY: MapElementArray,
        M.MARKER_ARRAY: MarkerArray,
        LANE_ARRAY: LaneArray,
        OCCUPANCY_GRID: OccupancyGrid,
        M.DIAGNOSTIC_ARRAY: DiagnosticArray,
    }


def playable_topics(sources: dict, bag) -> dict:
    """The input topics of types the replay plays; the others are named in a warning."""
    skipped = {t: m for t, m in sources.items() if m not in PLAYED_TYPES}
    if skipped:
        print(
            f"WARNING: {bag}: not played (types the node does not consume): "
            + ", ".join(f"{t} ({m})" for t, m in sorted(skipped.items())),
            file=sys.stderr,
        )
    return {t: m for t, m in sources.items() if m in PLAYED_TYPES}


class _RosSide:
    """rclpy publishers for the played topics and raw subscriptions recording the node's outputs."""

    def __init__(self, played: dict, writer: BagWriter, lock: threading.Lock, namespace: str = ""):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("maptr_replay", context=self.context)
        latched = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        normal = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        classes = _msg_classes()
        self.namespace = namespace  # topics as a node in it sees them; the recording keeps bag names
        self.pubs = {
            topic: self.node.create_publisher(
                classes[msgtype], in_namespace(namespace, topic), latched if topic == T.TF_STATIC else normal
            )
            for topic, msgtype in played.items()
        }
        self.writer, self.lock = writer, lock
        self.received = dict.fromkeys(RECORDED, 0)
        self.last_output = None
        self.last_diagnostics: bytes | None = None  # CDR of the latest /diagnostics
        self.stamps_out: list[int] = []
        record_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for topic, msgtype in RECORDED.items():
            self.node.create_subscription(
                classes[msgtype],
                in_namespace(namespace, topic),
                lambda data, t=topic, m=msgtype: self._record(t, m, data),
                record_qos,
                raw=True,
            )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="replay_spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:
            pass

    def _record(self, topic: str, msgtype: str, data: bytes) -> None:
        now = time.time_ns()
        with self.lock:
            self.writer.write_raw(topic, msgtype, now, data)
            self.received[topic] += 1
            if topic in (T.ELEMENTS, T.LANES, T.DRIVABLE):
                self.last_output = time.monotonic()  # the node still works: the drain waits
            if topic == T.ELEMENTS:
                self.stamps_out.append(M.cdr_header_stamp_ns(data))
            elif topic == T.DIAGNOSTICS:
                self.last_diagnostics = bytes(data)

    def node_counters(self) -> dict:
        """The latest ``/diagnostics`` of the node, flattened ({key: value}; empty before one came)."""
        if self.last_diagnostics is None:
            return {}
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        from maptr_ros.ros.diagnostics import diagnostics_to_dict

        out = {}
        for values in diagnostics_to_dict(
            deserialize_message(self.last_diagnostics, DiagnosticArray)
        ).values():
            out.update(values)
        return out

    def publish(self, topic: str, data: bytes) -> None:
        self.pubs[topic].publish(data)

    def matched(self, topics) -> list[str]:
        """Topics (of ``topics``) that no subscriber listens to yet."""
        return [t for t in topics if self.pubs[t].get_subscription_count() == 0]

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def start_node_process(opt: ReplayOptions, log_path: Path, env: dict) -> subprocess.Popen:
    """Start ``map_node`` (stdout and stderr to ``log_path``, its command line first)."""
    from maptr_ros.ros_process import start_logged

    return start_logged(node_argv(opt), env, log_path, echo_command=True)


def _log_tail(path: Path, n: int = 30) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def _show_log_tail(path: Path) -> None:
    """The end of the node's log on stderr (before the one-line error that names the log)."""
    tail = _log_tail(path)
    if tail:
        print(f"--- end of the node's log ({path}) ---\n{tail}\n---", file=sys.stderr, flush=True)


def _wait_ready(ros: _RosSide, image_topics: list, proc, log_path, timeout_s: float) -> None:
    """Until every image topic has a subscriber and ``/map/elements`` a publisher."""
    deadline = time.monotonic() + timeout_s
    while True:
        unmatched = ros.matched(image_topics)
        has_output = ros.node.count_publishers(in_namespace(ros.namespace, T.ELEMENTS)) > 0
        if not unmatched and has_output:
            time.sleep(0.5)  # let the node see our subscriptions too
            return
        if proc is not None and proc.poll() is not None:
            _show_log_tail(log_path)
            raise RuntimeError(
                f"map_node exited with code {proc.returncode} before it was ready (log: {log_path})"
            )
        if time.monotonic() > deadline:
            what = (f"no subscriber on {unmatched}" if unmatched else "") + (
                "" if has_output else " no publisher of /map/elements"
            )
            if proc is not None:
                _show_log_tail(log_path)
            where = f" (log: {log_path})" if proc is not None else ""
            raise TimeoutError(
                f"the map node did not come up within {timeout_s:.0f} s ({what.strip()}){where}"
            )
        time.sleep(0.1)


def _preroll(reader: BagReader, adapter: Adapter, sources: dict, start: int) -> list:
    """Latched data a node needs before the first image: every /tf_static message and the first
    camera_info per camera at or after the window start."""
    out = []
    static = adapter.static_message(start)
    if static is not None:
        out.append((T.TF_STATIC, bytes(M.typestore().serialize_cdr(static, M.TF_MESSAGE))))
    infos = {t for t, m in sources.items() if m == M.CAMERA_INFO}
    statics = [t for t, m in sources.items() if adapter.topic(t, m) == T.TF_STATIC]
    for m in reader.messages(statics):
        a = adapter.apply(m)
        if a is not None:
            out.append((a.topic, a.data))
    seen = set()
    for m in reader.messages(infos, start=start):
        if m.topic not in seen:
            seen.add(m.topic)
            a = adapter.apply(m)
            out.append((a.topic, a.data))
        if seen == infos:
            break
    return out


@dataclass
class _Playback:
    """What the timed playback needs and counts."""

    reader: BagReader
    adapter: Adapter
    sources: dict  # bag topic -> type of the played topics
    copies: set  # played topics also written to the recording
    anchor_topic: str
    images: int = 0
    anchors: int = 0
    played_s: float = 0.0


def _play(
    pb: _Playback,
    ros: _RosSide,
    writer: BagWriter,
    lock: threading.Lock,
    start: int,
    stop: int | None,
    rate: float,
    progress: bool,
) -> None:
    """Publish every message of the window at its time / ``rate``; log images, copy small topics."""
    from tqdm import tqdm

    wall0, perf0 = time.time_ns(), time.perf_counter()
    static = pb.adapter.static_message(start)
    if static is not None:
        writer.write(T.TF_STATIC, M.TF_MESSAGE, wall0, static)
    span = pb.reader.time_range()
    last = min(stop, span[1]) if span and stop else (span[1] if span else None)
    bar = tqdm(
        total=round((last - start) / 1e9, 2) if last else None,
        desc="replay",
        disable=not progress,
        bar_format="{l_bar}{bar}| {n:.2f}/{total_fmt} bag s [{elapsed}<{remaining}]",
    )
    shown, end = 0.0, start
    for m in pb.reader.messages(start=start, stop=stop):
        due = (m.log_time - start) / 1e9 / rate
        delay = perf0 + due - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        wall_due = wall0 + int(due * 1e9)
        end = m.log_time
        progressed = round((m.log_time - start) / 1e9, 2)
        if progressed > shown:
            bar.update(progressed - shown)
            shown = progressed
        if m.topic in T.GT_TOPICS:
            with lock:
                writer.write_raw(m.topic, m.msgtype, wall_due, m.data)
            continue
        a = pb.adapter.apply(m) if m.topic in pb.sources else None
        if a is None:
            continue
        ros.publish(a.topic, a.data)
        if a.msgtype in IMAGE_TYPES:
            log = M.header(M.cdr_header_stamp_ns(a.data), a.topic)
            with lock:
                writer.write(T.REPLAY_LOG, M.HEADER, time.time_ns(), log)
            pb.images += 1
            pb.anchors += a.topic == pb.anchor_topic
        elif a.topic in pb.copies:
            with lock:
                writer.write_raw(a.topic, a.msgtype, wall_due, a.data)
    bar.close()
    pb.played_s = (end - start) / 1e9


def _drain(ros: _RosSide, proc, anchors: int, drain_s: float, diagnostics_period_s: float) -> None:
    """Wait until every anchor set has an output or the node has been quiet for ``drain_s``;
    then for one more ``/diagnostics`` so the node's final counters are recorded."""

    def alive():
        return proc is None or proc.poll() is None

    t_end = time.monotonic()
    while ros.received[T.ELEMENTS] < anchors and alive():
        if time.monotonic() - max(t_end, ros.last_output or t_end) > drain_s:
            break
        time.sleep(0.05)
    n_diag = ros.received[T.DIAGNOSTICS]
    deadline = time.monotonic() + diagnostics_period_s + 2.0
    while ros.received[T.DIAGNOSTICS] == n_diag and time.monotonic() < deadline and alive():
        time.sleep(0.05)


def replay_env(opt: ReplayOptions) -> dict:
    """What a live replay changes in the DDS environment: with ``--start-node`` a private
    local-only one for the node and the replay (:func:`~maptr_ros.ros_process.local_dds_env`);
    with ``--domain-id`` alone only ``ROS_DOMAIN_ID`` (the caller's profile, discovery range and
    RMW stay, so a node started in the caller's environment is seen); else nothing."""
    from maptr_ros.ros_process import local_dds_env

    if opt.start_node:
        return local_dds_env(opt.domain_id)
    return {} if opt.domain_id is None else {"ROS_DOMAIN_ID": str(opt.domain_id)}


def _wait_diagnostics(ros: _RosSide, proc, timeout_s: float) -> None:
    """Until the node's first ``/diagnostics`` arrived (its counters before the first image: the
    recording's baseline, so that a long-running node's earlier replays are not counted)."""
    deadline = time.monotonic() + timeout_s
    while ros.received[T.DIAGNOSTICS] == 0 and time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            return
        time.sleep(0.05)


def rate_hint(counters: dict, sets: int, played_s: float, rate: float, outputs: int) -> dict:
    """When the node did not keep up (``outputs`` < ``sets``): its time per frame set (its
    ``/diagnostics``: mean ``end_to_end`` - ``queue_wait``), the time between sets the replay
    gave it, and a ``--rate`` at which it keeps up with a 2x margin ({} when it kept up or its
    diagnostics do not say)."""
    if outputs >= sets or sets < 2 or played_s <= 0:
        return {}

    def ms(stage):
        try:
            return float(counters.get(f"latency_ms/{stage}", "nan"))
        except ValueError:
            return float("nan")

    work = ms("end_to_end") - ms("queue_wait")
    gap = 1000.0 * played_s / (sets - 1) / rate  # wall ms between frame sets as played
    if not work > 0:
        return {}
    keep_up = rate * gap / work  # the rate at which one set arrives per set processed
    suggested = float(f"{0.5 * keep_up:.2g}")
    return {
        "node_ms_per_set": round(work, 1),
        "ms_between_sets": round(gap, 1),
        "suggested_rate": suggested if suggested < rate else None,
    }


def _say_rate_hint(hint: dict, sets: int, outputs: int, rate: float) -> None:
    if not hint:
        return
    line = (
        f"NOTE: {outputs} of {sets} frame sets got an output at --rate {rate}: the node takes "
        f"{hint['node_ms_per_set']:.0f} ms per set, the replay sent one every {hint['ms_between_sets']:.0f} ms"
    )
    if hint["suggested_rate"]:
        line += f"; --rate {hint['suggested_rate']} lets it process every set (a latest-frame node drops the rest)"
    print(line, file=sys.stderr)


def replay_live(bag, out, opt: ReplayOptions) -> dict:
    """Play ``bag`` into a node through DDS and record its outputs into the bag ``out``.

    Raises:
        BagError: an unreadable input bag; ValueError: bad options or nothing to play;
        RuntimeError: the node failed or published nothing (the recording is kept, marked failed).
    """
    if opt.rate <= 0:
        raise ValueError(f"--rate must be > 0, got {opt.rate}")
    params = replay_params(opt)  # what the node will read: file, --node-param, model file's cameras
    reader = BagReader(bag)
    adapter = Adapter.for_bag(reader, opt.remap, opt.conventional_names, opt.static_from_tf, params=params)
    sources = playable_topics(input_topics(reader, adapter), bag)
    played = {adapter.topic(t, m): m for t, m in sources.items()}
    if adapter.static_edges:
        played[T.TF_STATIC] = M.TF_MESSAGE
    images = sorted(t for t, m in played.items() if m in IMAGE_TYPES)
    if not images:
        raise ValueError(f"{bag}: no image topics to play (topics: {sorted(reader.topics)})")
    cameras = camera_topics(params, adapter.remap, images)
    missing = [c for c, t in cameras.items() if t is None]
    if len(missing) == len(cameras):
        print(
            f"WARNING: none of the node's image topics "
            f"({sorted(node_image_topic(params, c) for c in missing)}) is in the bag "
            f"(played: {images}); use --remap or --conventional-names",
            file=sys.stderr,
        )
    elif missing:
        print(
            f"WARNING: {bag}: no images for camera(s) {missing} (topics "
            f"{sorted(node_image_topic(params, c) for c in missing)}): the node cannot complete a frame set",
            file=sys.stderr,
        )
    _, start, stop = played_window(reader, opt)
    pb = _Playback(reader, adapter, sources, copied_topics(played), cameras.get(params.anchor_camera) or "")

    from maptr_ros.ros_process import clean_stale_shm, stop_process

    clean_stale_shm()
    env = replay_env(opt)
    os.environ.update(env)
    out = Path(out)
    custom = custom_data(bag, opt, "live", params, cameras)
    custom["maptr.dds"] = json.dumps(dds_settings(os.environ))
    writer = BagWriter(out, custom)
    lock = threading.Lock()
    log_path = out / "node.log"
    proc = start_node_process(opt, log_path, dict(os.environ)) if opt.start_node else None
    ros, error, code = None, None, None
    try:
        ros = _RosSide(played, writer, lock, opt.namespace)
        print(f"waiting for the map node (domain {os.environ.get('ROS_DOMAIN_ID', '0')})...", file=sys.stderr)
        _wait_ready(ros, [t for t in cameras.values() if t] or images, proc, log_path, opt.wait_s)
        _wait_diagnostics(ros, proc, params.diagnostics_period_s + 2.0)
        for topic, data in _preroll(reader, adapter, sources, start):
            ros.publish(topic, data)
        time.sleep(0.3)
        _play(pb, ros, writer, lock, start, stop, opt.rate, opt.progress)
        _drain(ros, proc, pb.anchors, opt.drain_s, params.diagnostics_period_s)
        hint = rate_hint(ros.node_counters(), pb.anchors, pb.played_s, opt.rate, ros.received[T.ELEMENTS])
        _say_rate_hint(hint, pb.anchors, ros.received[T.ELEMENTS], opt.rate)
        summary = {
            "mode": "live",
            "out": str(out),
            "played_s": pb.played_s,
            "images_published": pb.images,
            "anchor_sets_published": pb.anchors,
            "outputs": ros.received[T.ELEMENTS],
            "markers": ros.received[T.MARKERS],
            "diagnostics": ros.received[T.DIAGNOSTICS],
            "input_problems": list(reader.problems),
        } | hint
        if summary["outputs"] == 0:
            why = f"cameras {missing} have no images in the bag" if missing else "see the node's log"
            why += f"; node log: {log_path}" if proc is not None else ""
            error = RuntimeError(
                f"{bag}: the node published no output for the {pb.anchors} frame sets played ({why}); "
                f"recording kept in {out}"
            )
    except BaseException as exc:
        error = exc
        raise
    finally:
        if ros is not None:
            ros.close()
        if proc is not None:
            code = stop_process(proc, signal.SIGINT, 10.0)
            print(f"map_node exited with code {code} (log: {log_path})", file=sys.stderr)
        if proc is not None and code != 0 and error is None:
            _show_log_tail(log_path)
            error = RuntimeError(
                f"map_node exited with code {code} (recording kept in {out}; log: {log_path})"
            )
        writer.set_custom_data(outcome_data(reader, error))
        writer.close()
    if proc is not None:
        summary["node_exit_code"] = code
    if error is not None:
        raise error
    return summary
