"""The node's processing chain built from its parameters: one set of ``build_*`` functions.

``map_node`` (configure) and the bag tools (``maptr-replay --offline``, the pictures) build the
pipeline, rig, transform buffer, calibration source and camera synchroniser here and only here,
so the node and the offline replay compute the same thing. :func:`describe` lists every setting
the pieces were built with (a test compares both paths with it). No ROS imports.
"""

from __future__ import annotations

from maptr_ros.vocabulary import MODEL_LIDAR_POSE_KEY

from .calibration import CalibrationSource
from .camera_sync import CameraSync
from .tf_buffer import TransformBuffer

SYNC_HISTORY_EXTRA = 2
"""Frames kept per camera beyond ``max_pending_sets`` (bounded image memory)."""


def build_pipeline(params):
    """:class:`~maptr_ros.pipeline.MapPipeline` with the node's model file, device, precision,
    top-k and per-class thresholds; ``torch_threads`` > 0 sets torch's thread count first (call
    it on the thread that runs inference: OpenMP keeps a thread team per calling thread).

    Raises:
        FileNotFoundError: no such model file.
        ValueError: bad device / precision / thresholds, or ``cameras`` not matching the model
            (``cameras`` left at the default follow the model: :func:`follow_model_cameras`).
    """
    from maptr_ros.pipeline import MapPipeline

    from .model_cameras import follow_model_cameras

    if params.torch_threads > 0:
        import torch

        torch.set_num_threads(params.torch_threads)
    pipe = MapPipeline(
        params.model_file or None,
        device=params.device,
        precision=params.precision,
        max_elements=params.max_elements or None,
        backend=params.backend,
    )
    pipe.set_thresholds(params.thresholds(pipe.cfg.class_names))
    check_cameras(follow_model_cameras(params, pipe.cfg.cam_names), pipe)
    return pipe


def check_cameras(params, pipeline) -> None:
    """Raise ValueError when ``cameras`` does not name as many cameras as the model expects."""
    cfg = pipeline.cfg
    if len(params.cameras) != cfg.num_cams:
        names = ", ".join(cfg.cam_names)
        raise ValueError(
            f"parameter 'cameras' names {len(params.cameras)} cameras but model "
            f"'{pipeline.model_name}' expects {cfg.num_cams} ({names})"
        )


def build_rig(params):
    """The ``rig_file`` as a :class:`maptr_ros.data.rig.Rig`, None without one.

    Raises:
        ValueError / OSError: an unreadable or malformed rig file (naming it).
    """
    if not params.rig_file:
        return None
    from maptr_ros.data.rig import load_rig_yaml

    return load_rig_yaml(params.rig_file)


def build_transform_buffer(params, cache_s: float | None = None) -> TransformBuffer:
    """A :class:`TransformBuffer` with the node's tolerance; ``cache_s`` overrides ``tf_cache_s``
    (offline: a bag's transforms are all loaded first, so its whole length is kept)."""
    return TransformBuffer(
        cache_s=params.tf_cache_s if cache_s is None else cache_s, tolerance_s=params.tf_tolerance_s
    )


def camera_info_wait_s(params) -> float:
    """How long CameraInfo is waited for before the rig stands in (0 without CameraInfo topics)."""
    return params.camera_info_wait_s if params.camera_info_topic else 0.0


def model_lidar_pose(params, model_meta: dict | None = None):
    """(4, 4) pose of the model's frame in ``base_frame``: the ``lidar_pose`` parameter, else the
    model file's meta (:data:`MODEL_LIDAR_POSE_KEY`), else the nuScenes ``lidar_top``.

    Raises:
        ValueError: a malformed pose in the parameter or in the model file.
    """
    import numpy as np

    from maptr_ros.calibration import checked_matrices

    pose = params.lidar_pose_matrix()
    if pose is not None:
        return pose
    value = (model_meta or {}).get(MODEL_LIDAR_POSE_KEY)
    if value is not None:
        try:
            return checked_matrices(f"model file meta '{MODEL_LIDAR_POSE_KEY}'", value, (4, 4))
        except ValueError as exc:
            raise ValueError(f"{exc} (set lidar_pose to override)") from None
    from maptr_ros.data.rig import nuscenes_rig

    return np.array(nuscenes_rig().lidar2ego)


def build_calibration(
    params, tf: TransformBuffer, rig=None, pipeline_cfg=None, clock_ns=None, model_meta=None
) -> CalibrationSource:
    """The :class:`CalibrationSource` of the node's cameras and frames; 2-D models
    (``pipeline_cfg.code_size == 2``, or no config) put their outputs on the ground plane; the
    model's frame at :func:`model_lidar_pose` (``model_meta``: the loaded model file's meta).
    ``clock_ns``: the clock of the camera_info wait (default: monotonic)."""
    kwargs = {} if clock_ns is None else {"clock_ns": clock_ns}
    return CalibrationSource(
        params.cameras,
        tf,
        params.base_frame,
        params.lidar_frame,
        params.fixed_frame,
        params.output_frame,
        params.motion_compensation,
        rig,
        ground_plane=pipeline_cfg is None or pipeline_cfg.code_size == 2,
        camera_info_wait_s=camera_info_wait_s(params),
        lidar2ego=model_lidar_pose(params, model_meta),
        camera_model=params.camera_model,
        **kwargs,
    )


def build_camera_sync(params) -> CameraSync:
    """The :class:`CameraSync` of the node's cameras, anchor, slop and pending-set bound."""
    return CameraSync(
        params.cameras,
        params.anchor_camera,
        int(params.sync_slop_s * 1e9),
        max_pending=params.max_pending_sets,
        history=params.max_pending_sets + SYNC_HISTORY_EXTRA,
    )


def describe(calib: CalibrationSource, sync: CameraSync, pipeline=None) -> dict:
    """Every setting the pieces were built with (plain values; rig matrices as lists), for
    comparing two assemblies. The transform buffer's cache length is left out on purpose: the
    node keeps ``tf_cache_s``, the offline replay a whole bag."""
    out = {
        "cameras": list(calib.cameras),
        "frames": (calib.base, calib.lidar, calib.fixed, calib.output),
        "motion_compensation": calib.motion_compensation,
        "ground_plane": calib.ground_plane,
        "camera_info_wait_ns": calib.camera_info_wait_ns,
        "rig_intrinsics": {c: k.tolist() for c, k in sorted(calib.rig_k.items())},
        "rig_cam2ego": {c: t.tolist() for c, t in sorted(calib.rig_c2e.items())},
        "lidar2ego": calib.lidar2ego.tolist(),
        "camera_model": calib.camera_model,
        "rig_size": calib.rig_size,
        "tf_tolerance_ns": calib.tf.tolerance_ns,
        "sync": {
            "cameras": list(sync.cameras),
            "anchor": sync.anchor,
            "slop_ns": sync.slop_ns,
            "max_pending": sync.max_pending,
            "history": {c: sync._frames[c].maxlen for c in sync.cameras},  # CameraSync keeps no other record
        },
    }
    if pipeline is not None:
        out["pipeline"] = {
            "model": pipeline.model_name,
            "device": str(pipeline.device),
            "precision": pipeline.precision,
            "backend": pipeline.backend,
            "thresholds": pipeline.thresholds.tolist(),
            "max_elements": pipeline.max_elements,
        }
    return out


def build_tracker(params, pipeline_cfg=None):
    """The :class:`~maptr_ros.tracking.tracker.Tracker` of the node's ``track_*`` parameters (in
    the model's frame, field of view = the model's x/y range ``pipeline_cfg.pc_range``), None
    with ``tracking`` off."""
    if not params.tracking:
        return None
    from maptr_ros.tracking.tracker import Tracker, TrackerConfig

    fov = None
    if pipeline_cfg is not None:
        x0, y0, _, x1, y1, _ = (float(v) for v in pipeline_cfg.pc_range)
        fov = (x0, y0, x1, y1)
    return Tracker(
        TrackerConfig(
            gate_m=params.track_gate_m,
            min_hits=params.track_min_hits,
            max_misses=params.track_max_misses,
            smoothing=params.track_smoothing,
            coast=params.track_coast,
            merge_m=params.track_merge_m,
            fov=fov,
        )
    )


def build_local_map(params):
    """The :class:`~maptr_ros.tracking.local_map.LocalMap` of the node (None with ``local_map`` or
    ``tracking`` off)."""
    if not (params.tracking and params.local_map):
        return None
    from maptr_ros.tracking.local_map import LocalMap

    return LocalMap(params.local_map_radius_m, params.local_map_max_elements, params.track_gate_m)
