"""A bag's camera inputs as the map node sees them, without DDS.

:class:`BagInputs` applies the replay's topic/frame adaptation (:class:`~maptr_ros.bag.remap.Adapter`),
loads every transform of the bag into a :class:`~maptr_ros.ros.tf_buffer.TransformBuffer`, keeps
camera_info in a :class:`~maptr_ros.ros.calibration.CalibrationSource` and synchronises the
cameras with the node's :class:`~maptr_ros.ros.camera_sync.CameraSync`, all built from the node's
parameters by the node's own ``build_*`` functions (:mod:`maptr_ros.ros.assembly`). Used by the
offline replay and by the pictures.
"""

from __future__ import annotations

from . import messages as M
from . import topics as T
from .io import BagReader
from .remap import Adapter

NOT_PLAYED = {*T.GT_TOPICS, T.ELEMENTS, T.MARKERS, T.LANES, T.DRIVABLE, T.DIAGNOSTICS, T.REPLAY_LOG}
IMAGE_TYPES = (M.COMPRESSED_IMAGE, M.IMAGE)
WHOLE_BAG_CACHE_S = 1e7
"""Transform history of a bag's buffer: every transform is loaded before the first frame set."""


def input_topics(reader: BagReader, adapter: Adapter) -> dict:
    """{bag topic: message type} of the topics a node consumes (everything but outputs and GT)."""
    return {
        t: m
        for t, m in reader.topics.items()
        if t not in NOT_PLAYED and adapter.topic(t, m) not in NOT_PLAYED
    }


def load_transforms(reader: BagReader, adapter: Adapter | None = None, tolerance_s: float = 0.1, tf=None):
    """Every ``/tf`` and ``/tf_static`` transform of a bag (after adaptation) in one buffer
    (``tf``: the buffer to fill, default a new one keeping the whole bag)."""
    from maptr_ros.ros.tf_buffer import TransformBuffer

    adapter = adapter or Adapter()
    tf = tf if tf is not None else TransformBuffer(cache_s=WHOLE_BAG_CACHE_S, tolerance_s=tolerance_s)
    first = next(reader.messages(), None)
    static = adapter.static_message(first.log_time if first else 0)
    if static is not None:
        tf.add_tf_message(static, static=True)
    for m in reader.messages([t for t, m in reader.topics.items() if m == M.TF_MESSAGE]):
        a = adapter.apply(m)
        if a is not None and a.topic in (T.TF, T.TF_STATIC):
            tf.add_tf_message(a.decode(), static=a.topic == T.TF_STATIC)
    return tf


class BagInputs:
    """Camera inputs of a bag, configured by the node's parameters.

    Args:
        reader: the bag.
        params: :class:`maptr_ros.ros.node_params.NodeParams`.
        adapter: topic / frame adaptation (none by default).
        pipeline_cfg: the model's config (2-D models put their outputs on the ground plane, as
            the node does; None: the ground plane).
        model_meta: the model file's meta (the pose of the model's frame,
            :func:`~maptr_ros.ros.assembly.model_lidar_pose`; None: the parameter or nuScenes').

    The camera_info wait (``camera_info_wait_s``) runs on the frame sets' stamps
    (:meth:`missing`), where the node uses its clock.
    """

    def __init__(
        self, reader: BagReader, params, adapter: Adapter | None = None, pipeline_cfg=None, model_meta=None
    ):
        from maptr_ros.ros.assembly import (
            build_calibration,
            build_camera_sync,
            build_rig,
            build_transform_buffer,
        )

        self.reader, self.params = reader, params
        self.adapter = adapter or Adapter()
        self.sources = input_topics(reader, self.adapter)
        self.played = {self.adapter.topic(t, m): m for t, m in self.sources.items()}
        template = params.image_topic if params.compressed else params.raw_image_topic
        self.image_cam = {params.topic(template, c): c for c in params.cameras}
        self.info_cam = (
            {params.topic(params.camera_info_topic, c): c for c in params.cameras}
            if params.camera_info_topic
            else {}
        )
        missing = [t for t in self.image_cam if t not in self.played]
        if missing:
            raise ValueError(
                f"{reader.path}: the node's image topics {missing} are not in the bag "
                f"(topics after adaptation: {sorted(self.played)}); use --remap or "
                f"--conventional-names"
                + (f"; not read: {reader.describe_skipped()}" if reader.skipped else "")
            )
        self.tf = load_transforms(
            reader, self.adapter, tf=build_transform_buffer(params, cache_s=WHOLE_BAG_CACHE_S)
        )
        self.calib = build_calibration(
            params, self.tf, build_rig(params), pipeline_cfg, model_meta=model_meta
        )
        self.sync = build_camera_sync(params)
        self.bad_camera_info: list[str] = []
        from maptr_ros.ros.undistort import Undistorter

        self.undistort = Undistorter()

    def stream(self, start: int | None = None, stop: int | None = None, topics=None):
        """Yield ``("message", BagMessage)`` for every adapted input message and every ``/map/gt``
        message, and ``("set", FrameSet)`` for every complete frame set (items: image BagMessages)."""
        from maptr_ros.ros.calibration import camera_info_from_msg

        for m in self.reader.messages(topics, start=start, stop=stop):
            if m.topic in T.GT_TOPICS:
                yield "message", m
                continue
            if m.topic not in self.sources:
                continue
            a = self.adapter.apply(m)
            if a is None:
                continue
            yield "message", a
            if a.topic in self.info_cam:
                try:
                    self.calib.set_camera_info(self.info_cam[a.topic], camera_info_from_msg(a.decode()))
                except ValueError as exc:
                    self.bad_camera_info.append(str(exc))
            elif a.topic in self.image_cam and a.msgtype in IMAGE_TYPES:
                for fs in self.sync.add(self.image_cam[a.topic], M.cdr_header_stamp_ns(a.data), a):
                    yield "set", fs

    def missing(self, fs, frames: dict) -> list[str]:
        """What the node would still wait for at frame set ``fs`` (the camera_info wait starts
        at the first set and runs on set stamps); ``frames``: camera -> image frame id."""
        self.calib.start_camera_info_wait(fs.stamp_ns)
        return self.calib.missing(frames, now_ns=fs.stamp_ns)

    def decode_images(self, fs) -> tuple[list, dict, dict]:
        """(images (N) uint8 BGR in camera order, camera -> (H, W), camera -> frame id).

        Raises:
            ImageDecodeError: an undecodable image; ValueError: an unsupported distortion model.
        """
        from maptr_ros.ros.image_codec import decode_image_msg

        images, sizes, frames = [], {}, {}
        for cam in self.params.cameras:
            msg = fs.items[cam].decode()
            img = decode_image_msg(msg)
            if self.params.camera_model == "raw" and cam in self.calib.info:
                img = self.undistort(cam, self.calib.info[cam], img)
            images.append(img)
            sizes[cam], frames[cam] = img.shape[:2], msg.header.frame_id
        return images, sizes, frames

    def calibrate(self, fs, sizes: dict, frames: dict) -> tuple:
        """(:class:`~maptr_ros.calibration.Calibration` for the pipeline, T_output_lidar (4,4)) of
        a frame set.

        Raises:
            WrongImageSizeError, MissingCameraInfoError, MissingTransformError, StaleTransformError.
        """
        return self.calib.calib(fs.stamp_ns, fs.stamps_ns, sizes, frames)
