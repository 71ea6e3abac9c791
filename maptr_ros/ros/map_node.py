"""``ros2 run maptr_ros map_node``: surround camera images in, vectorized map elements out.

A thin managed (lifecycle) rclpy node around :class:`maptr_ros.pipeline.MapPipeline`:

* ``configure`` (unconfigured -> inactive): read the parameters, load the model, subscribe to
  CameraInfo, ``/tf`` and ``/tf_static``, create the publishers and the diagnostics timer;
* ``activate`` (inactive -> active): subscribe to the images, start the inference worker and
  enable the ``map/elements``, ``map/markers``, ``map/lanes`` and ``map/drivable`` lifecycle
  publishers (and ``map/local``, the
  tracker's local map, published by a timer every ``local_map_period_s``; tracking itself runs
  in the processor, :mod:`maptr_ros.tracking`);
* ``deactivate`` undoes ``activate``; ``cleanup`` undoes ``configure`` (parameters are read again
  on the next ``configure``); ``shutdown`` from any state releases everything.

With ``autostart`` (the default) the node configures and activates itself, so ``ros2 run`` alone
runs it; a failed automatic configure ends the process with code 1 and the reason. With
``autostart:=false`` it waits in ``unconfigured`` for ``ros2 lifecycle set /map_node configure``
(or a launch file's lifecycle manager); a failed configure is logged and the node stays
unconfigured, ready for another try. Under a nav2-style lifecycle manager (``autostart:=false``,
transitions by ``change_state``) the node has no bond: set the manager's ``bond_timeout`` to 0.

Topic names are relative (``<camera>/image_raw/compressed`` for each camera name,
``map/elements``...): ``-r __ns:=/perception`` moves every input and output; ``/tf``, ``/tf_static`` and ``/diagnostics``
stay global. Parameters marked live (:func:`~.node_params.is_live`: score thresholds,
``max_elements``, marker lifetime and width, ...) apply at once when set; a change of any other
parameter while the node is configured is refused with the reason (it is read at ``configure``).
``shutdown`` (from any state) finalizes the node and ends the process with code 0.

Callbacks only store messages: images go into :class:`CameraSync`; a completed set starts decoding
in the processor's thread pool (so decoding overlaps the inference of the set before) and replaces
the one waiting in a one-slot mailbox (:class:`.LatestSlot`, the latest-frame policy: a replaced
set counts as dropped and its pending decodes are cancelled); the worker thread waits for the decoded images, calibrates, runs
the pipeline and publishes. All torch work (loading the model at configure, inference while active)
runs on that one thread: OpenMP keeps a thread team per calling thread, and a second team on a
small machine makes every parallel region wait for sleeping threads (inference about 1.5x slower
when the model is loaded on the executor thread and run on another). Every fault (undecodable image, wrong size or encoding, missing camera,
missing or stale transform, NaN output) is logged (throttled), counted on ``/diagnostics`` and
skipped. SIGINT / SIGTERM end the process with code 0.
"""

from __future__ import annotations

import signal
import sys
import time
import traceback
from concurrent.futures import ThreadPoolExecutor

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from maptr_msgs.msg import LaneArray, MapElementArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from maptr_ros.vocabulary import (
    DRIVABLE_TOPIC,
    ELEMENTS_TOPIC,
    LANES_TOPIC,
    LOCAL_MAP_TOPIC,
    MARKERS_TOPIC,
    DiagKey,
)

from .assembly import build_calibration, build_camera_sync, build_pipeline, build_rig, build_transform_buffer
from .calibration import camera_info_from_msg
from .camera_sync import FrameSet
from .convert import time_to_ns
from .diagnostics import NodeStats, hardware_id, stats_to_msg
from .frame_processor import FrameSetProcessor
from .latest_slot import LatestSlot
from .lifecycle_guard import guard_change_state
from .model_cameras import follow_model_cameras
from .node_params import (
    TOPIC_PARAMS,
    check_camera_topic,
    coerce_param,
    is_live,
    legacy_camera_topic,
    ros_defaults,
    spec,
)
from .param_declaration import declare_params, read_params

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class MapNode(LifecycleNode):
    """The map node: a lifecycle node (see the module docstring for the transitions)."""

    def __init__(self, **kwargs):
        super().__init__("map_node", **kwargs)
        self._refused_params = declare_params(self)  # out-of-range overrides: configure fails
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.params = None
        self.pipeline = None
        self.processor = None
        self._slot = LatestSlot()  # (FrameSet, decode futures, received time) for the worker
        self._worker = None  # Future of the worker loop on the torch thread
        self._torch = ThreadPoolExecutor(max_workers=1, thread_name_prefix="map_node_torch")
        self._image_subs = []
        self._entities = []  # (destroy function, entity) made by configure
        self._frames: dict = {}  # camera -> last image header frame id
        self._ready = False
        self._last_log: dict = {}  # fault kind -> monotonic time of its last log line
        self.autostarting = False  # a failed configure / activate then ends the process
        guard_change_state(self)  # invalid transition ids are refused, not fatal

    def _configured(self) -> bool:
        return self.params is not None and self._state_machine.current_state[1] in ("inactive", "active")

    def _check_parameters(self, parameters) -> SetParametersResult:
        """Refuse a change that would be silently ignored (a parameter read at configure, while
        the node is configured) or is invalid (wrong type, out of range), with the reason."""
        configured = self._configured()
        defaults = ros_defaults()
        changes = {}
        try:
            for param in parameters:
                name = param.name
                if configured and not is_live(name):
                    state = self._state_machine.current_state[1]
                    raise ValueError(
                        f"parameter '{name}' is read at configure and the node is {state}: deactivate "
                        f"and cleanup it, set the parameter, then configure"
                    )
                value = coerce_param(name, param.value, defaults.get(name, 0.0))
                spec(name).check(name, value)
                if name in TOPIC_PARAMS:
                    check_camera_topic(name, legacy_camera_topic(name, value)[0])
                changes[name] = value
            if configured:
                self.params.with_values(changes)  # the combination stays valid
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        """A parameter set after start-up replaces an override refused at declaration; a live
        parameter applies at once while configured."""
        for param in parameters:
            self._refused_params.pop(param.name, None)
        changes = {p.name: p.value for p in parameters if is_live(p.name)}
        if not changes or not self._configured() or self.pipeline is None:
            return
        self.params = p = self.params.with_values(changes)
        self.pipeline.set_thresholds(p.thresholds(self.pipeline.cfg.class_names))
        self.pipeline.max_elements = p.max_elements or None
        if self.processor is not None:
            self.processor.p = p
        self.stats.fault_window_s = p.fault_window_s
        self.get_logger().info("applied " + ", ".join(f"{k} = {v}" for k, v in changes.items()))

    @property
    def autostart(self) -> bool:
        """The ``autostart`` parameter (ValueError if it is not a bool)."""
        return coerce_param("autostart", self.get_parameter("autostart").value, True)

    # ------------------------------------------------------------------ lifecycle transitions
    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self._configure()
        except Exception as exc:
            self.get_logger().error(f"configure failed: {type(exc).__name__}: {exc}{self._exiting()}")
            self._release()
            return FAILURE
        return SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # enables the lifecycle publishers
        if ret != SUCCESS:
            return ret
        try:
            self._activate()
        except Exception as exc:
            self.get_logger().error(f"activate failed: {type(exc).__name__}: {exc}{self._exiting()}")
            self._deactivate()
            super().on_deactivate(state)  # back to inactive: disable the publishers again
            return FAILURE
        return SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self.release()
        self.get_logger().info(f"shutdown from '{state.label}': finalized, exiting")
        return SUCCESS

    def _exiting(self) -> str:
        return "; autostart: exiting" if self.autostarting else ""

    @property
    def finalized(self) -> bool:
        """The node reached ``finalized`` (``shutdown``): the process ends."""
        return self._state_machine.current_state[1] == "finalized"

    def on_error(self, state) -> TransitionCallbackReturn:
        self.get_logger().error(f"error in state '{state.label}': releasing everything")
        self.release()
        return SUCCESS

    def release(self) -> None:
        """Stop the worker and destroy everything configure and activate created (any state)."""
        self._deactivate()
        self._release()

    def destroy_node(self):
        self.release()
        self._torch.shutdown(wait=False)
        return super().destroy_node()

    # ------------------------------------------------------------------ what the transitions do
    def _keep(self, destroy, entity):
        self._entities.append((destroy, entity))
        return entity

    def _configure(self) -> None:
        notes: list = []
        p = read_params(self, self._refused_params, notes)
        self._ready, self._frames, self._last_log, self._said = False, {}, {}, set()
        log = self.get_logger()
        for note in notes:
            log.warning(note)
        self.pipeline = self._torch.submit(build_pipeline, p).result()  # on the torch thread
        cfg = self.pipeline.cfg
        self.params = p = follow_model_cameras(p, cfg.cam_names)  # cameras left at the default
        self.stats = NodeStats(p.cameras, fault_window_s=p.fault_window_s)
        log.info(
            f"model '{self.pipeline.model_name}' ({cfg.name}, classes "
            f"{', '.join(cfg.class_names)}) on {p.backend} {p.device}/{p.precision}"
        )
        rig = build_rig(p)
        if rig is not None:
            log.info(f"rig file {p.rig_file} fills in missing camera_info and extrinsics")
        self.tf = build_transform_buffer(p)
        self.calib = build_calibration(p, self.tf, rig, cfg, model_meta=self.pipeline.meta)
        self._hardware_id = hardware_id(self.pipeline.model_name, p.cameras)
        self.sync = build_camera_sync(p)  # bounded image memory
        static_qos = QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        sub = self.destroy_subscription
        self._keep(sub, self.create_subscription(TFMessage, "/tf", lambda m: self._on_tf(m, False), 100))
        self._keep(
            sub, self.create_subscription(TFMessage, "/tf_static", lambda m: self._on_tf(m, True), static_qos)
        )
        for cam in p.cameras if p.camera_info_topic else ():
            self._keep(
                sub,
                self.create_subscription(
                    CameraInfo,
                    p.node_topic(p.camera_info_topic, cam),
                    lambda m, c=cam: self._on_camera_info(c, m),
                    qos_profile_sensor_data,
                ),
            )
        out_qos = QoSProfile(
            depth=p.output_qos_depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
        )
        lifecycle_pub = self.destroy_lifecycle_publisher
        self.pub_elements = self._keep(
            lifecycle_pub, self.create_lifecycle_publisher(MapElementArray, ELEMENTS_TOPIC, out_qos)
        )
        self.pub_markers = self._keep(
            lifecycle_pub, self.create_lifecycle_publisher(MarkerArray, MARKERS_TOPIC, out_qos)
        )
        self.pub_lanes = self._keep(
            lifecycle_pub, self.create_lifecycle_publisher(LaneArray, LANES_TOPIC, out_qos)
        )
        grid_qos = QoSProfile(  # transient local: nav2's static layer (and late joiners) get the last grid
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.pub_drivable = self._keep(
            lifecycle_pub, self.create_lifecycle_publisher(OccupancyGrid, DRIVABLE_TOPIC, grid_qos)
        )
        self.pub_diag = self._keep(
            self.destroy_publisher, self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        )
        self._keep(self.destroy_timer, self.create_timer(p.diagnostics_period_s, self._on_diagnostics_timer))
        self.processor = FrameSetProcessor(p, self.calib, self.pipeline, self.stats, self._fault)
        self.pub_local = None
        self._local_stamp_ns = None  # stamp of the last frame set fed to the local map
        if self.processor.local_map is not None:
            local_qos = QoSProfile(
                depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
            )
            self.pub_local = self._keep(
                lifecycle_pub, self.create_lifecycle_publisher(MapElementArray, LOCAL_MAP_TOPIC, local_qos)
            )
            self._keep(self.destroy_timer, self.create_timer(p.local_map_period_s, self._on_local_map_timer))

    def _activate(self) -> None:
        p = self.params
        msg_type = CompressedImage if p.compressed else Image
        template = p.image_topic if p.compressed else p.raw_image_topic
        reliability = (
            ReliabilityPolicy.BEST_EFFORT if p.image_qos == "sensor_data" else ReliabilityPolicy.RELIABLE
        )
        qos = QoSProfile(depth=p.image_qos_depth, reliability=reliability)
        for cam in p.cameras:
            topic = p.node_topic(template, cam)
            self._image_subs.append(
                self.create_subscription(msg_type, topic, lambda m, c=cam: self._on_image(c, m), qos)
            )
        self._slot.open()
        self._worker = self._torch.submit(self._work)
        self.get_logger().info(
            f"listening to {len(p.cameras)} cameras ({msg_type.__name__} on "
            f"{self._image_subs[0].topic_name} ...), anchor {p.anchor_camera}, slop {p.sync_slop_s} s, "
            f"camera_model {p.camera_model}; publishing {self.pub_elements.topic_name} and "
            f"{self.pub_markers.topic_name} in '{p.output_frame}'"
        )

    def _deactivate(self) -> None:
        left = self._slot.close()
        if left is not None and self.processor is not None:
            self.processor.cancel(left[1])
        if self._worker is not None:
            try:
                self._worker.result(timeout=10.0)
            except Exception as exc:
                self.get_logger().error(f"inference worker did not stop cleanly: {exc!r}")
            self._worker = None
        for sub in self._image_subs:
            self.destroy_subscription(sub)
        self._image_subs = []

    def _release(self) -> None:
        for destroy, entity in reversed(self._entities):
            destroy(entity)
        self._entities = []
        if self.processor is not None:
            self.processor.close()
        self.processor = self.pipeline = None

    # ------------------------------------------------------------------ callbacks (tiny)
    def _on_tf(self, msg, static: bool) -> None:
        problems: list = []
        jumps = self.tf.stats.time_jumps + self.tf.stats.outliers
        self.tf.add_tf_message(msg, static, problems)
        if problems:
            more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
            self._fault("bad_input", f"{'/tf_static' if static else '/tf'}: {problems[0]}{more}; refused")
        if self.tf.stats.time_jumps + self.tf.stats.outliers != jumps:
            self._time_jump("/tf", self.tf.stats.last_jump)

    def _on_camera_info(self, camera: str, msg) -> None:
        try:
            info = camera_info_from_msg(msg)
        except ValueError as exc:
            self._fault("bad_input", str(exc))
            return
        self.calib.set_camera_info(camera, info)
        if self.params.camera_model == "rectified" and info.distorted:
            self._note_once(
                f"distortion/{camera}",
                f"{camera}: camera_info has distortion D = {[round(v, 4) for v in info.d]} "
                f"({info.distortion_model}) but camera_model is rectified: images used as they come "
                "(camera_model:=raw undistorts them)",
            )

    def _note_once(self, key: str, message: str | None) -> None:
        """A persistent condition: on /diagnostics while it lasts, logged once (None clears it)."""
        self.stats.set_note(key, message)
        if message and key not in self._said:
            self._said.add(key)
            self.get_logger().warning(message)

    def _check_frames(self) -> None:
        """Motion compensation state and the model's frame against a lidar frame on tf."""
        on, why = self.calib.compensation()
        self.stats.set_value(DiagKey.MOTION_COMPENSATION, why)
        missing = self.params.motion_compensation and not on
        self._note_once(
            DiagKey.MOTION_COMPENSATION,
            f"motion compensation {why}: cameras taken at the anchor's pose" if missing else None,
        )
        self._note_once("lidar_pose", self.calib.lidar_disagreement())

    def _on_image(self, camera: str, msg) -> None:
        self.stats.frame(camera)
        self._frames[camera] = msg.header.frame_id
        jumps = self.sync.stats.time_jumps
        sets = self.sync.add(camera, time_to_ns(msg.header.stamp), msg)
        if self.sync.stats.time_jumps != jumps:
            self._time_jump("images", self.sync.stats.last_jump)
        for fs in sets:
            self._offer(fs)

    def _time_jump(self, source: str, what: str) -> None:
        """Count a time jump of the inputs and log it (throttled like the faults)."""
        self.stats.count(DiagKey.TIME_JUMPS)
        key, now = f"{DiagKey.TIME_JUMPS} {source}", time.monotonic()
        if now - self._last_log.get(key, -1e9) >= self.params.log_throttle_s:
            self._last_log[key] = now
            self.get_logger().warning(f"time jump in the {source}: {what}")

    def _offer(self, fs: FrameSet) -> None:
        if not self._ready:
            self.calib.start_camera_info_wait()
            missing = self.calib.missing(self._frames)
            self.stats.set_waiting(missing)
            if missing:
                self.stats.count(DiagKey.WAITING)
                self.get_logger().info(
                    "waiting for " + ", ".join(missing), throttle_duration_sec=self.params.log_throttle_s
                )
                return
            self._ready = True
            self._check_frames()
            stand_ins = self.calib.stand_ins(self._frames)
            self.get_logger().info(
                "camera_info and extrinsics known: running inference"
                + (f"; the rig file stands in for {', '.join(stand_ins)}" if stand_ins else "")
            )
        if (
            self.params.skip_without_subscribers
            and self.pub_elements.get_subscription_count() == 0
            and self.pub_markers.get_subscription_count() == 0
            and self.pub_lanes.get_subscription_count() == 0
            and self.pub_drivable.get_subscription_count() == 0
        ):
            self.stats.count(DiagKey.NO_SUBSCRIBERS)
            self.stats.set_idle(True)
            return
        self.stats.set_idle(False)
        received = time.monotonic()
        decoding = self.processor.start_decode(fs.items)
        replaced = self._slot.put((fs, decoding, received))
        if replaced is not None:
            self.stats.count(DiagKey.DROPPED)
            self.processor.cancel(replaced[1])

    def _on_local_map_timer(self) -> None:
        """Publish the local map (in fixed_frame, stamped like the last frame set it took in)."""
        stamp = self._local_stamp_ns
        if stamp is None or self.pub_local is None or not self.pub_local.is_activated:
            return
        msg = self.processor.local_map_msg(stamp)
        if msg is not None:
            self.pub_local.publish(msg)

    def _on_diagnostics_timer(self) -> None:
        self.stats.set_sync(self.sync.stats)
        if self.processor is not None:
            state = self.processor.tracking_state
            self.stats.set_value("tracking", state)
            self._note_once("tracking", f"tracking {state}" if state.startswith("in the ego frame") else None)
        if not self._ready:
            self.stats.set_waiting(self.calib.missing(self._frames))
        else:
            self._check_frames()
        msg = stats_to_msg(
            self.stats.snapshot(), self.get_name(), self.get_clock().now().to_msg(), self._hardware_id
        )
        self.pub_diag.publish(msg)

    def _fault(self, kind: str, message: str) -> None:
        """Count a skipped set and log it, throttled per fault kind."""
        self.stats.fault(kind, message)
        now = time.monotonic()
        if now - self._last_log.get(kind, -1e9) >= self.params.log_throttle_s:
            self._last_log[kind] = now
            self.get_logger().warning(f"{kind}: {message} (skipped; {self.stats.faults[kind]} so far)")

    # ------------------------------------------------------------------ worker thread
    def _work(self) -> None:
        while (job := self._slot.take()) is not None:
            fs, decoding, received = job
            try:
                self._process(fs, decoding, received)
            except Exception as exc:
                self._fault("inference", f"{type(exc).__name__}: {exc}")
                self.get_logger().debug(traceback.format_exc())

    def _process(self, fs: FrameSet, decoding: list, received: float) -> None:
        self.stats.stage("queue_wait", time.monotonic() - received)
        t0 = time.perf_counter()
        out = self.processor(fs.stamp_ns, fs.stamps_ns, fs.items, decoding)
        if out is None:
            return
        t1 = time.perf_counter()
        self.pub_elements.publish(out[0])
        self.pub_markers.publish(out[1])
        t2 = time.perf_counter()
        lanes, grid = self.processor.lane_msgs()  # after the elements: they are not delayed
        if lanes is not None:
            self.pub_lanes.publish(lanes)
        if grid is not None:
            self.pub_drivable.publish(grid)
        self.stats.published()
        self._local_stamp_ns = fs.stamp_ns
        self.stats.stage("publish", t2 - t1)
        self.stats.stage("end_to_end", time.monotonic() - received)
        self.stats.stage("node_overhead", (t2 - t0) - self.stats.last("pipeline_model"))


def _check_params_files(argv) -> None:
    """Raise ValueError naming a ``--params-file`` that is missing or not YAML (rcl would print
    an error line and rclpy a traceback)."""
    import yaml

    argv = list(argv)
    for flag, path in zip(argv, argv[1:]):
        if flag != "--params-file":
            continue
        try:
            with open(path) as f:
                yaml.safe_load(f)
        except FileNotFoundError:
            raise ValueError(f"{path}: params file not found") from None
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the params file ({exc.strerror})") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not a YAML params file ({' '.join(str(exc).split())})") from None


def _check_topic_overrides(argv) -> None:
    """Raise ValueError for a ``-p <topic parameter>:=`` holding a ``{camera}`` template: rcl
    would die parsing it as YAML (``{`` opens a mapping) with two lines that do not say why."""
    argv = list(argv)
    for flag, item in zip(argv, argv[1:]):
        name, sep, value = item.partition(":=")
        if flag not in ("-p", "--param") or not sep or name not in TOPIC_PARAMS or "{" not in value:
            continue
        new, note = legacy_camera_topic(name, value)
        if note:
            raise ValueError(f"-p {item}: {{camera}} templates are gone: write -p {name}:={new}")
        check_camera_topic(name, value)


class _Signals:
    """SIGINT / SIGTERM: during start-up they raise KeyboardInterrupt (the start-up ends with one
    line); once the node spins they only set ``stop``, which the spin loop checks after each wait.
    An exception raised from a signal handler lands in whatever runs at that moment, and inside
    an rclpy call pybind11 turns it into a RuntimeError (``Unable to convert call argument``)."""

    def __init__(self):
        self.spinning = False
        self.stop = False

    def __call__(self, signum, frame):
        self.stop = True
        if not self.spinning:
            raise KeyboardInterrupt


FINALIZED_LINGER_S = 1.0
"""How long a finalized node still answers requests (the ``shutdown`` reply, a ``get_state``
right after it) before the process ends."""


def _linger(executor, seconds: float) -> None:
    end = time.monotonic() + seconds
    while rclpy.ok() and time.monotonic() < end:
        executor.spin_once(timeout_sec=min(0.1, max(0.0, end - time.monotonic())))


def main(args=None) -> int:
    """Entry point of ``ros2 run maptr_ros map_node``; returns 0 on SIGINT / SIGTERM (also during
    start-up) and once the node is finalized (``shutdown``), 1 when the automatic configure / activate fails or the command line is unusable
    (a missing or malformed params file: one line on stderr, no traceback)."""
    node = None
    executor = None
    code = 0
    # SIGINT / SIGTERM end the spin loop here, so the worker stops while the context is still valid
    # (rclpy's own handlers shut the context down first: the worker's last publish then failed).
    signals = _Signals()
    signal.signal(signal.SIGINT, signals)  # see maptr_ros/ros/__init__.py
    signal.signal(signal.SIGTERM, signals)
    try:
        _check_params_files(sys.argv if args is None else args)
        _check_topic_overrides(sys.argv if args is None else args)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        node = MapNode()
        executor.add_node(node)
        if node.autostart:
            node.autostarting = True  # the transition's error line is the one line of a failed start
            for trigger in (node.trigger_configure, node.trigger_activate):
                if trigger() != SUCCESS:
                    raise SystemExit(1)
            node.autostarting = False
        signals.spinning = True
        while rclpy.ok() and not node.finalized and not signals.stop:
            executor.spin_once(timeout_sec=0.25)  # a timeout: the signal handlers run (the wait is in C)
        if node.finalized and not signals.stop:
            _linger(executor, FINALIZED_LINGER_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        if not signals.spinning:
            print("map_node: interrupted during start-up", file=sys.stderr)
    except SystemExit as exc:
        code = int(exc.code or 0)
    except Exception as exc:
        if signals.stop:  # a signal's KeyboardInterrupt, wrapped by the C call it landed in
            if not signals.spinning:
                print("map_node: interrupted during start-up", file=sys.stderr)
            return _shut_down(node, executor, 0)
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        kind = "" if isinstance(exc, ValueError) else f"{type(exc).__name__}: "
        msg = f"map_node: {kind}{text}"
        (node.get_logger().fatal(msg) if node else print(msg, file=sys.stderr))
        code = 1
    return _shut_down(node, executor, code)


def _shut_down(node, executor, code: int) -> int:
    """Release the node, the executor and the context; returns ``code``."""
    try:
        if node is not None:
            node.release()
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    except KeyboardInterrupt:  # a second Ctrl-C while shutting down
        pass
    return code


if __name__ == "__main__":
    sys.exit(main())
