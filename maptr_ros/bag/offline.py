"""``maptr-replay --offline``: the node's processing, in-process, over every frame set of a bag.

The same pieces as ``map_node``, built by the same functions (:mod:`maptr_ros.ros.assembly`: its
parameters parsed by :class:`~maptr_ros.ros.node_params.NodeParams`, the pipeline,
:class:`~maptr_ros.ros.camera_sync.CameraSync`, :class:`~maptr_ros.ros.tf_buffer.TransformBuffer`,
:class:`~maptr_ros.ros.calibration.CalibrationSource`) and its
:class:`~maptr_ros.ros.frame_processor.FrameSetProcessor`, without DDS and without a
latest-frame policy: every complete frame set is processed, in stamp order, so the result is
deterministic. All transforms of the bag are known from the start; the camera_info wait runs on
the frame sets' stamps. Outputs are written at their
input stamp; the output bag has the layout of a live replay (without ``/replay/published``) and
ends with one ``/diagnostics`` message holding the counters.
"""

from __future__ import annotations

import dataclasses

from maptr_ros.vocabulary import DiagKey

from . import messages as M
from . import topics as T
from .inputs import BagInputs
from .io import BagReader, BagWriter
from .remap import Adapter
from .replay_options import ReplayOptions, copied_topics, custom_data, played_window
from .typestore import LANE_ARRAY, OCCUPANCY_GRID


def replay_params(opt: ReplayOptions):
    """The node's parameters of a replay (live and offline): the parameter file (default
    config/map_node.yaml), then ``opt.node_params`` (``name:=value``, parsed like ``-p``), then
    ``opt.model_file``; ``cameras`` left at the default follow the model file, as in the node
    (:func:`~maptr_ros.ros.model_cameras.with_model_cameras`)."""
    from maptr_ros.ros.model_cameras import with_model_cameras

    params = T.node_params(opt.params_file).with_overrides(opt.node_params)
    if opt.model_file:
        params = dataclasses.replace(params, model_file=str(opt.model_file))
    return with_model_cameras(params)


def build_offline(bag, opt: ReplayOptions) -> tuple:
    """(params, reader, adapter, pipeline, BagInputs) of an offline replay of ``bag``: the node's
    pieces from the node's ``build_*`` functions (:mod:`maptr_ros.ros.assembly`)."""
    from maptr_ros.ros.assembly import build_pipeline

    params = replay_params(opt)
    reader = BagReader(bag)
    adapter = Adapter.for_bag(reader, opt.remap, opt.conventional_names, opt.static_from_tf, params=params)
    pipeline = build_pipeline(params)
    return params, reader, adapter, pipeline, BagInputs(reader, params, adapter, pipeline.cfg, pipeline.meta)


def replay_offline(bag, out, opt: ReplayOptions) -> dict:
    """Run the node's processing over every frame set of ``bag``; write the output bag ``out``."""
    from rclpy.serialization import serialize_message
    from tqdm import tqdm

    from maptr_ros.ros.convert import ns_to_time
    from maptr_ros.ros.diagnostics import NodeStats, hardware_id, stats_to_msg
    from maptr_ros.ros.frame_processor import FrameSetProcessor

    params, reader, adapter, pipeline, inputs = build_offline(bag, opt)
    _, start, stop = played_window(reader, opt)
    copies = copied_topics(inputs.played)
    stats = NodeStats(params.cameras, fault_window_s=params.fault_window_s)
    ids = hardware_id(pipeline.model_name, params.cameras)
    process = FrameSetProcessor(params, inputs.calib, pipeline, stats)

    writer = BagWriter(out, custom_data(bag, opt, "offline", params))
    last = start
    local_every_ns = int(params.local_map_period_s * 1e9)
    local_last = None  # stamp of the last local map written
    stand_ins = None  # what the rig file filled in when inference started
    bar = tqdm(desc="offline", unit="set", disable=not opt.progress)
    try:
        static = adapter.static_message(start)
        if static is not None:
            writer.write(T.TF_STATIC, M.TF_MESSAGE, start, static)
        for kind, item in inputs.stream(start, stop):
            if kind == "message":
                last = item.log_time
                if item.topic in T.GT_TOPICS or item.topic in copies:
                    writer.write_raw(item.topic, item.msgtype, item.log_time, item.data)
                if item.topic in inputs.image_cam:
                    stats.frame(inputs.image_cam[item.topic])
                continue
            bar.update(1)
            images = {cam: m.decode() for cam, m in item.items.items()}
            frames = {c: m.header.frame_id for c, m in images.items()}
            missing = inputs.missing(item, frames)
            stats.set_waiting(missing)
            if missing:
                stats.count(DiagKey.WAITING)
                continue
            if stand_ins is None:
                stand_ins = inputs.calib.stand_ins(frames)
            result = process(item.stamp_ns, item.stamps_ns, images)
            if result is not None:
                stats.published()
                writer.write_raw(T.ELEMENTS, M.ELEMENT_ARRAY, item.stamp_ns, serialize_message(result[0]))
                writer.write_raw(T.MARKERS, M.MARKER_ARRAY, item.stamp_ns, serialize_message(result[1]))
                lanes, grid = process.lane_msgs()
                if lanes is not None:
                    writer.write_raw(T.LANES, LANE_ARRAY, item.stamp_ns, serialize_message(lanes))
                if grid is not None:
                    writer.write_raw(T.DRIVABLE, OCCUPANCY_GRID, item.stamp_ns, serialize_message(grid))
                local = process.local_map_msg(item.stamp_ns)
                if local is not None and (local_last is None or item.stamp_ns - local_last >= local_every_ns):
                    local_last = item.stamp_ns  # at the node's lower rate, on the sets' clock
                    writer.write_raw(T.LOCAL_MAP, M.ELEMENT_ARRAY, item.stamp_ns, serialize_message(local))
        bar.close()
        for text in inputs.bad_camera_info:
            stats.fault("bad_input", text)
        stats.set_sync(inputs.sync.stats)
        snap = stats.snapshot()
        writer.write_raw(
            T.DIAGNOSTICS,
            M.DIAGNOSTIC_ARRAY,
            last,
            serialize_message(stats_to_msg(snap, "map_node", ns_to_time(last), ids)),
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
        "outputs": counts.get(DiagKey.PUBLISHED, 0),
        "waiting": counts.get(DiagKey.WAITING, 0),
        "rig_stands_in": stand_ins or [],
        "faults": snap["faults"],
        "tracking": process.tracking_state,
        "mean_ms": {k: v[0] for k, v in snap["stages"].items()},
    }
