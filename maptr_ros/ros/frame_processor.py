"""One synchronised frame set -> ``MapElementArray`` + ``MarkerArray``: what the node's worker does.

Decode the N images (a thread pool; JPEGs at a reduced size when the model input allows; with
``camera_model: raw`` each image is undistorted in the same pool thread, :mod:`.undistort`; the
node starts a set's decoding with :meth:`FrameSetProcessor.start_decode` as soon as the set is
complete, so it overlaps the previous set's inference), build the calibration
(:class:`CalibrationSource`), run :class:`MapPipeline`, move the elements and the model's
perception range (:func:`observed_area`) into the output frame and convert them. With
``tracking`` on, the model-frame elements go through the tracker first (:mod:`maptr_ros.tracking`,
ego motion from tf, see :meth:`FrameSetProcessor._track`) and feed the local map. Any fault of the set is classified (:data:`FAULT_OF_EXCEPTION`),
reported through ``on_fault(kind, message)`` and the set is skipped (``None``). Stage latencies go
to :class:`NodeStats`. Used by ``map_node`` and usable by offline tools with the node's
parameters, so both produce the same output for the same inputs.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from maptr_ros.elements import transform_elements
from maptr_ros.geometry import invert_rigid, output_from_lidar, transform_points
from maptr_ros.pipeline import NonFiniteOutputError
from maptr_ros.vocabulary import MAP_FRAME, ODOM_FRAME

from .assembly import build_local_map, build_tracker
from .calibration import MissingCameraInfoError, WrongImageSizeError
from .convert import element_points, elements_to_markers, elements_to_msg, ns_to_time
from .image_codec import ImageDecodeError, decode_image_msg, reduction_for
from .lane_output import LaneOutput
from .tf_buffer import MissingTransformError, StaleTransformError
from .undistort import Undistorter

# Exception of one frame set -> fault kind of maptr_ros.vocabulary.FAULT_KINDS (first match;
# subclasses before their bases).
FAULT_OF_EXCEPTION = (
    (ImageDecodeError, "decode"),
    (WrongImageSizeError, "wrong_size"),
    (MissingCameraInfoError, "missing_camera_info"),
    (StaleTransformError, "stale_transform"),
    (MissingTransformError, "missing_transform"),
    (NonFiniteOutputError, "nonfinite_output"),
    (ValueError, "bad_input"),
)
UNEXPECTED_FAULT = "inference"
"""Fault kind of any other exception (a bug or an environment problem)."""


def fault_kind(exc: BaseException) -> str | None:
    """The fault kind of an exception (None: unexpected, a bug or an environment problem)."""
    return next((k for t, k in FAULT_OF_EXCEPTION if isinstance(exc, t)), None)


def observed_area(pc_range) -> np.ndarray:
    """(4, 3) corners of the model's x/y perception range on its frame's plane (z = 0),
    counter-clockwise seen from above; ``pc_range`` = (x_min, y_min, z_min, x_max, y_max, z_max)."""
    x0, y0, _, x1, y1, _ = (float(v) for v in pc_range)
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


class FrameSetProcessor:
    """Frame set -> output messages, with the node's parameters.

    Args:
        params: :class:`maptr_ros.ros.node_params.NodeParams`.
        calib: the :class:`CalibrationSource` fed with CameraInfo and transforms.
        pipeline: a :class:`maptr_ros.pipeline.MapPipeline`.
        stats: :class:`NodeStats` receiving stage latencies.
        on_fault: ``(kind, message)`` callback for a skipped set (default: ``stats.fault``).
        workers: image decoding threads (default: min(cameras, CPU count)).
    """

    def __init__(self, params, calib, pipeline, stats, on_fault=None, workers: int | None = None):
        self.p, self.calib, self.pipeline, self.stats = params, calib, pipeline, stats
        self.on_fault = on_fault or stats.fault
        n = workers or min(len(params.cameras), os.cpu_count() or 1)
        self._pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="map_decode")
        self.undistort = Undistorter()
        self.area = observed_area(pipeline.cfg.pc_range)
        self.tracker = build_tracker(params, pipeline.cfg)
        self.local_map = build_local_map(params)
        self._last_pose = None  # (stamp_ns, fixed frame, T_fixed_base) of the last tracked set
        self.local_frame = None  # the fixed frame of the tracks' ego motion and the local map
        self.tracking_state = "off (tracking is false)" if self.tracker is None else "waiting"
        self.lanes = LaneOutput(pipeline.cfg.pc_range, calib.lidar2ego, pipeline.model_name)
        self._last_set = None  # (stamp_ns, model-frame elements, lidar2out) of the last output

    def close(self) -> None:
        self._pool.shutdown(wait=False)

    def reduction(self, camera: str) -> int:
        """JPEG decode reduction for a camera: the model input size must stay covered."""
        size = self.calib.full_size(camera)
        if not (self.p.compressed and self.p.jpeg_reduced_decode and size):
            return 1
        return reduction_for(*size, *self.pipeline.cfg.input_size)

    def start_decode(self, image_msgs: dict) -> list:
        """Submit the set's images to the decoding pool now; returns the futures (camera order)
        for ``__call__(..., decoding=)``. Cancel them with :meth:`cancel` if the set is dropped."""
        return [self._pool.submit(self._decode, c, image_msgs[c], self.reduction(c)) for c in self.p.cameras]

    def _decode(self, camera: str, msg, reduction: int):
        """Decode (and undistort with ``camera_model: raw``) in a pool thread (OpenCV releases the
        GIL); a fault is returned, not raised."""
        try:
            img = decode_image_msg(msg, reduction)
            info = self.calib.info.get(camera)
            if self.p.camera_model == "raw" and info is not None:
                img = self.undistort(camera, info, img, reduction)
            return img
        except ValueError as exc:  # ImageDecodeError included
            return exc

    @staticmethod
    def cancel(decoding: list) -> None:
        """Cancel the decodes of a dropped set that have not started yet."""
        for fut in decoding:
            fut.cancel()

    def __call__(self, stamp_ns: int, stamps_ns: dict, image_msgs: dict, decoding: list | None = None):
        """(MapElementArray, MarkerArray) for one set, or None (fault reported).

        Args:
            stamp_ns: the anchor stamp (the outputs' stamp).
            stamps_ns: camera -> stamp of its image.
            image_msgs: camera -> ``sensor_msgs/Image`` or ``CompressedImage``.
            decoding: futures from :meth:`start_decode` for these messages (None: decode now).
        """
        self._last_set = None
        try:
            return self._process(stamp_ns, stamps_ns, image_msgs, decoding)
        except Exception as exc:
            kind = fault_kind(exc)
            self.on_fault(kind or UNEXPECTED_FAULT, str(exc) if kind else f"{type(exc).__name__}: {exc}")
            return None

    def _ego_pose(self, stamp_ns: int):
        """(fixed frame, T_fixed_base (4x4)) at the stamp: ``fixed_frame``, else the other of
        odom / map (REP 105); (None, None) when tf has neither."""
        c = self.calib
        for frame in (c.fixed, *(f for f in (ODOM_FRAME, MAP_FRAME) if f != c.fixed)):
            try:
                if c.tf.has_frame(frame) and c.tf.can_transform(frame, c.base, None):
                    return frame, c.tf.lookup(frame, c.base, stamp_ns)
            except (MissingTransformError, StaleTransformError, ValueError):
                continue
        return None, None

    def _track(self, stamp_ns: int, elements: list) -> list:
        """Tracked elements of one set (model frame): the tracks moved by the ego motion between
        the last set's stamp and this one (``fixed_frame`` -> ``base_frame`` on tf at both); without
        it, tracked in the ego frame. A stamp before the last one restarts the tracks. The local
        map is fed with the shown tracks in ``fixed_frame``."""
        frame, pose = self._ego_pose(stamp_ns)
        last, l2e = self._last_pose, self.calib.lidar2ego
        if last is not None and (stamp_ns <= last[0] or frame != last[1]):
            self.tracker.reset()  # a time jump, or the fixed frame changed
            self.lanes.reset()
            last = None
        motion = None
        if pose is not None and last is not None:
            motion = invert_rigid(l2e) @ invert_rigid(pose) @ last[2] @ l2e
        self._last_pose = (stamp_ns, frame, pose)
        self.local_frame = frame
        if pose is None:
            self.tracking_state = (
                f"in the ego frame: no transform {self.calib.fixed} (or {ODOM_FRAME} / {MAP_FRAME}) -> "
                f"{self.calib.base} on /tf, tracks are not moved with the ego"
            )
        else:
            self.tracking_state = f"on (ego motion through {frame})"
        out = self.tracker.step(elements, motion if last is not None else np.eye(4))
        if self.local_map is not None and pose is not None:
            to_fixed = output_from_lidar(l2e, pose, False, self.calib.ground_plane)
            self.local_map.update(transform_elements(to_fixed, out), pose[:2, 3])
        return out

    def lane_msgs(self) -> tuple:
        """(``LaneArray`` or None, ``OccupancyGrid`` or None) of the last set :meth:`__call__`
        returned messages for, with the ``lanes`` / ``drivable`` parameters (off: None, no work);
        a failure is reported as fault ``lanes`` and gives (None, None)."""
        cfg, last = self.p.lane_config(), self._last_set
        if last is None or not (cfg.enable_lanes or cfg.enable_drivable):
            return None, None
        stamp_ns, elements, lidar2out = last
        t0 = time.perf_counter()
        try:
            out = self.lanes(cfg, elements, lidar2out, stamp_ns, self.p.output_frame)
        except Exception as exc:
            self.on_fault("lanes", f"{type(exc).__name__}: {exc}")
            return None, None
        self.stats.stage("lanes", time.perf_counter() - t0)
        return out

    def local_map_msg(self, stamp_ns: int):
        """``MapElementArray`` of the local map in the fixed frame of the ego motion (None without a
        local map or before the ego motion was known)."""
        if self.local_map is None or self.local_frame is None:
            return None
        pipe = self.pipeline
        return elements_to_msg(
            self.local_map.elements(),
            ns_to_time(stamp_ns),
            self.local_frame,
            pipe.class_names,
            pipe.model_name,
            float(pipe.thresholds.min()),
        )

    def _process(self, stamp_ns, stamps_ns, image_msgs, decoding):
        p, pipe = self.p, self.pipeline
        t0 = time.perf_counter()
        reductions = {cam: self.reduction(cam) for cam in p.cameras}
        decoded = [f.result() for f in (decoding or self.start_decode(image_msgs))]
        images, sizes, frames = [], {}, {}
        for cam, img in zip(p.cameras, decoded):
            if isinstance(img, ImageDecodeError):
                raise ImageDecodeError(f"{cam}: {img}")
            if isinstance(img, ValueError):
                raise ValueError(str(img))  # names the camera
            images.append(img)
            sizes[cam] = img.shape[:2]
            frames[cam] = image_msgs[cam].header.frame_id
        t1 = time.perf_counter()
        calib, lidar2out = self.calib.calib(stamp_ns, stamps_ns, sizes, frames, reductions)
        t2 = time.perf_counter()
        result = pipe.run(images, calib)
        t3 = time.perf_counter()
        elements = result.elements
        if self.tracker is not None:
            elements = self._track(stamp_ns, elements)
        self._last_set = (stamp_ns, elements, lidar2out)
        elements = transform_elements(lidar2out, elements)
        stamp = ns_to_time(stamp_ns)
        points = element_points(elements)
        msg = elements_to_msg(
            elements,
            stamp,
            p.output_frame,
            pipe.class_names,
            pipe.model_name,
            float(pipe.thresholds.min()),
            points,
            observed_area=transform_points(lidar2out, self.area),
        )
        markers = elements_to_markers(
            elements, stamp, p.output_frame, p.marker_lifetime_s, p.marker_line_width, points
        )
        t4 = time.perf_counter()
        for name, seconds in (("decode_images", t1 - t0), ("calibration", t2 - t1), ("to_messages", t4 - t3)):
            self.stats.stage(name, seconds)
        for name, seconds in result.timings.items():
            self.stats.stage(f"pipeline_{name}", seconds)
        return msg, markers
