"""``maptr-replay --offline``: the node's processing, in-process, over every frame set of a bag.

The same pieces as ``map_node`` (its parameters, :class:`~maptr_ros.ros.camera_sync.CameraSync`,
:class:`~maptr_ros.ros.tf_buffer.TransformBuffer`, :class:`~maptr_ros.ros.calibration.CalibrationSource`
and its :class:`~maptr_ros.ros.frame_processor.FrameSetProcessor`), without DDS and without a
latest-frame policy: every complete frame set is processed, in stamp order, so the result is
deterministic. All transforms of the bag are known from the start. Outputs are written at their
input stamp; the output bag has the layout of a live replay (without ``/replay/published``) and
ends with one ``/diagnostics`` message holding the counters.
"""

from __future__ import annotations

import yaml

from . import messages as M
from . import topics as T
from .inputs import BagInputs
from .io import BagReader, BagWriter
from .remap import Adapter
from .replay_options import ReplayOptions, copied_topics, custom_data, played_window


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
    from maptr_ros.pipeline import MapPipeline

    pipe = MapPipeline(
        params.model_file or None,
        device=params.device,
        precision=params.precision,
        max_elements=params.max_elements or None,
    )
    pipe.set_thresholds(params.thresholds(pipe.cfg.class_names))
    return pipe


def replay_offline(bag, out, opt: ReplayOptions) -> dict:
    """Run the node's processing over every frame set of ``bag``; write the output bag ``out``."""
    from rclpy.serialization import serialize_message
    from tqdm import tqdm

    from maptr_ros.ros.convert import ns_to_time
    from maptr_ros.ros.diagnostics import NodeStats, stats_to_msg
    from maptr_ros.ros.frame_processor import FrameSetProcessor

    params = T.node_params(opt.params_file)
    apply_node_params(params, opt.node_params)
    if opt.model_file:
        params.model_file = str(opt.model_file)
    if params.torch_threads > 0:
        import torch

        torch.set_num_threads(params.torch_threads)
    reader = BagReader(bag)
    _, start, stop = played_window(reader, opt)
    adapter = Adapter.for_bag(reader, opt.remap, opt.conventional_names, opt.static_from_tf)
    pipeline = build_pipeline(params)
    inputs = BagInputs(reader, params, adapter, ground_plane=pipeline.cfg.code_size == 2)
    copies = copied_topics(inputs.played)
    stats = NodeStats(params.cameras)
    process = FrameSetProcessor(params, inputs.calib, pipeline, stats)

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
            bar.update(1)
            images = {cam: m.decode() for cam, m in item.items.items()}
            missing = inputs.calib.missing({c: m.header.frame_id for c, m in images.items()})
            stats.set_waiting(missing)
            if missing:
                stats.count("waiting")
                continue
            result = process(item.stamp_ns, item.stamps_ns, images)
            if result is not None:
                stats.published()
                writer.write_raw(T.ELEMENTS, M.ELEMENT_ARRAY, item.stamp_ns, serialize_message(result[0]))
                writer.write_raw(T.MARKERS, M.MARKER_ARRAY, item.stamp_ns, serialize_message(result[1]))
        bar.close()
        for text in inputs.bad_camera_info:
            stats.fault("bad_input", text)
        stats.set_sync(inputs.sync.stats)
        snap = stats.snapshot()
        writer.write_raw(
            T.DIAGNOSTICS,
            M.DIAGNOSTIC_ARRAY,
            last,
            serialize_message(stats_to_msg(snap, "map_node", ns_to_time(last))),
        )
    finally:
        process.close()
        writer.close()
    counts = snap["counts"]
    return {
        "mode": "offline",
        "out": str(out),
        "sets_complete": inputs.sync.stats.complete,
        "sets_incomplete": inputs.sync.stats.incomplete,
        "outputs": counts.get("published", 0),
        "waiting": counts.get("waiting", 0),
        "faults": snap["faults"],
        "mean_ms": {k: v[0] for k, v in snap["stages"].items()},
    }
