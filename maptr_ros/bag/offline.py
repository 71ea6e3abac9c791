"""``maptr-replay --offline``: the node's processing, in-process, over every frame set of a bag.

The same pieces as ``map_node`` (its parameters, :class:`~maptr_ros.ros.camera_sync.CameraSync`,
:class:`~maptr_ros.ros.tf_buffer.TransformBuffer`, :class:`~maptr_ros.ros.calibration.CalibrationSource`,
:class:`~maptr_ros.pipeline.MapPipeline` and the message conversion), without DDS and without a
latest-frame policy: every complete frame set is processed, in stamp order, so the result is
deterministic. All transforms of the bag are known from the start. Outputs are written at their
input stamp; the output bag has the layout of a live replay (without ``/replay/published``) and
ends with one ``/diagnostics`` message holding the counters.
"""
from __future__ import annotations

import time

import yaml

from . import messages as M
from . import topics as T
from .inputs import BagInputs
from .io import BagReader, BagWriter
from .remap import Adapter
from .replay import ReplayOptions, copied_topics, custom_data, played_window


def apply_node_params(params, items) -> None:
    """Apply ``["name:=value", ...]`` (YAML values) to a NodeParams, like ``-p name:=value``."""
    for item in items or ():
        name, sep, value = item.partition(":=")
        if not sep:
            raise ValueError(f"node parameter '{item}' must look like NAME:=VALUE")
        parsed = yaml.safe_load(value) if value else ""
        if name.startswith("score_threshold."):
            cls = name.split(".", 1)[1]
            if cls == "default":
                params.score_threshold_default = float(parsed)
            else:
                params.score_thresholds[cls] = float(parsed)
        elif hasattr(params, name):
            setattr(params, name, parsed)
        else:
            raise ValueError(f"unknown node parameter '{name}'")
    params.validate()


def build_pipeline(params):
    """MapPipeline with the node's model, device, precision and per-class thresholds."""
    from maptr_ros.pipeline import MapPipeline, resolve_thresholds

    pipe = MapPipeline(params.model_file or None, device=params.device, precision=params.precision,
                       score_threshold=params.score_threshold_default,
                       max_elements=params.max_elements or None)
    pipe.thresholds = resolve_thresholds(params.thresholds(pipe.class_names), pipe.class_names)
    return pipe


class _Processor:
    """One frame set -> (MapElementArray, MarkerArray) CDR bytes, or None (counted like the node)."""

    def __init__(self, params, inputs, pipeline, stats):
        self.p, self.inputs, self.pipe, self.stats = params, inputs, pipeline, stats

    def __call__(self, fs):
        from rclpy.serialization import serialize_message

        from maptr_ros.pipeline import NonFiniteOutputError, transform_elements
        from maptr_ros.ros.calibration import MissingCameraInfoError, WrongImageSizeError
        from maptr_ros.ros.convert import elements_to_markers, elements_to_msg, ns_to_time
        from maptr_ros.ros.image_codec import ImageDecodeError
        from maptr_ros.ros.tf_buffer import MissingTransformError, StaleTransformError

        p = self.p
        t0 = time.perf_counter()
        try:
            images, sizes, frames = self.inputs.decode_images(fs)
        except ImageDecodeError as exc:
            return self.stats.fault("decode", str(exc))
        missing = self.inputs.calib.missing(frames)
        self.stats.set_waiting(missing)
        if missing:
            return self.stats.count("waiting")
        t1 = time.perf_counter()
        kinds = {WrongImageSizeError: "wrong_size", MissingCameraInfoError: "missing_camera_info",
                 StaleTransformError: "stale_transform", MissingTransformError: "missing_transform",
                 NonFiniteOutputError: "nonfinite_output"}
        try:
            calib, lidar2out = self.inputs.calibrate(fs, sizes, frames)
            result = self.pipe.run(images, calib)
        except (ValueError, LookupError, NonFiniteOutputError) as exc:
            return self.stats.fault(kinds.get(type(exc), "bad_input"), str(exc))
        elements = transform_elements(lidar2out, result.elements)
        stamp = ns_to_time(fs.stamp_ns)
        msg = elements_to_msg(elements, stamp, p.output_frame, self.pipe.class_names,
                              self.pipe.model_name, float(self.pipe.thresholds.min()))
        markers = elements_to_markers(elements, stamp, p.output_frame, p.marker_lifetime_s,
                                      p.marker_line_width)
        self.stats.published()
        self.stats.stage("decode_images", t1 - t0)
        for name, seconds in result.timings.items():
            self.stats.stage(f"pipeline_{name}", seconds)
        self.stats.stage("end_to_end", time.perf_counter() - t0)
        return serialize_message(msg), serialize_message(markers)


def replay_offline(bag, out, opt: ReplayOptions) -> dict:
    """Run the pipeline over every frame set of ``bag``; write the output bag ``out``."""
    from rclpy.serialization import serialize_message
    from tqdm import tqdm

    from maptr_ros.ros.convert import ns_to_time
    from maptr_ros.ros.diagnostics import NodeStats, stats_to_msg

    params = T.node_params(opt.params_file)
    apply_node_params(params, opt.node_params)
    if opt.model_file:
        params.model_file = str(opt.model_file)
    if params.torch_threads > 0:
        import torch

        torch.set_num_threads(params.torch_threads)
    reader = BagReader(bag)
    adapter = Adapter.for_bag(reader, opt.remap, opt.conventional_names, opt.static_from_tf)
    inputs = BagInputs(reader, params, adapter)
    copies = copied_topics(inputs.played)
    _, start, stop = played_window(reader, opt)
    stats = NodeStats(params.cameras)
    process = _Processor(params, inputs, build_pipeline(params), stats)

    writer = BagWriter(out, custom_data(bag, opt, "offline", params))
    last = start
    bar = tqdm(desc="offline", unit="set", disable=not opt.progress)
    try:
        static = adapter.static_message(start)
        if static is not None:
            writer.write(T.TF_STATIC, M.TF_MESSAGE, start, static)
        for kind, item in inputs.stream(start, stop):
            if kind == "message":
                last = item.log_time
                if item.topic == T.GT or item.topic in copies:
                    writer.write_raw(item.topic, item.msgtype, item.log_time, item.data)
                if item.topic in inputs.image_cam:
                    stats.frame(inputs.image_cam[item.topic])
                continue
            out_msgs = process(item)
            bar.update(1)
            if out_msgs:
                writer.write_raw(T.ELEMENTS, M.ELEMENT_ARRAY, item.stamp_ns, out_msgs[0])
                writer.write_raw(T.MARKERS, M.MARKER_ARRAY, item.stamp_ns, out_msgs[1])
        bar.close()
        for text in inputs.bad_camera_info:
            stats.fault("bad_input", text)
        stats.set_sync(inputs.sync.stats)
        snap = stats.snapshot()
        writer.write_raw(T.DIAGNOSTICS, M.DIAGNOSTIC_ARRAY, last,
                         serialize_message(stats_to_msg(snap, "map_node", ns_to_time(last))))
    finally:
        writer.close()
    counts = snap["counts"]
    return {"mode": "offline", "out": str(out), "sets_complete": inputs.sync.stats.complete,
            "sets_incomplete": inputs.sync.stats.incomplete, "outputs": counts.get("published", 0),
            "waiting": counts.get("waiting", 0), "faults": snap["faults"],
            "mean_ms": {k: v[0] for k, v in snap["stages"].items()}}
