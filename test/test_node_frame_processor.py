"""FrameSetProcessor: one set of image messages -> output messages, faults classified and skipped."""

import numpy as np
import pytest
import torch
from sensor_msgs.msg import CompressedImage

from maptr_ros.model import build_model, get_config
from maptr_ros.pipeline import MapPipeline
from maptr_ros.ros.calibration import CalibrationSource, CameraInfo
from maptr_ros.ros.convert import ns_to_time, time_to_ns
from maptr_ros.ros.diagnostics import NodeStats
from maptr_ros.ros.frame_processor import FrameSetProcessor
from maptr_ros.ros.image_codec import encode_compressed
from maptr_ros.ros.node_params import NodeParams
from maptr_ros.ros.tf_buffer import TransformBuffer
from maptr_ros.testing.frames import frame_image, make_rig

STAMP = 1_700_000_000_500_000_000


@pytest.fixture(scope="module")
def processor():
    torch.manual_seed(0)
    cfg = get_config("tiny")
    pipe = MapPipeline.from_model(build_model(cfg), cfg, score_threshold=0.0, name="rand")
    rig, cams = make_rig(0.5)  # 800x450: JPEGs decoded at 1/2
    tf = TransformBuffer()
    tf.set_transform("base_link", "lidar_top", rig.lidar2ego, static=True)
    calib = CalibrationSource(cams, tf)
    for k, c in enumerate(cams):
        tf.set_transform("base_link", c, rig.cam2ego[k], static=True)
        calib.set_camera_info(c, CameraInfo(rig.intrinsics[k], rig.width, rig.height, c))
    faults = []
    stats = NodeStats(cams)
    proc = FrameSetProcessor(
        NodeParams(tracking=False), calib, pipe, stats, on_fault=lambda kind, msg: faults.append((kind, msg))
    )
    msgs = {}
    for k, c in enumerate(cams):
        m = CompressedImage(format="jpeg", data=encode_compressed(frame_image(k, 0, rig.width, rig.height)))
        m.header.stamp, m.header.frame_id = ns_to_time(STAMP), c
        msgs[c] = m
    yield proc, msgs, faults, stats, cams
    proc.close()


def test_outputs_and_reduced_decode(processor):
    proc, msgs, faults, stats, cams = processor
    assert proc.reduction("cam_front") == 2
    msg, markers = proc(STAMP, dict.fromkeys(cams, STAMP), msgs)
    assert faults == []
    assert time_to_ns(msg.header.stamp) == STAMP and msg.header.frame_id == "base_link"
    assert len(msg.elements) == get_config("tiny").max_num and msg.model_name == "rand"
    assert len(markers.markers) == len(msg.elements) + 1
    z = np.array([p.z for e in msg.elements for p in e.points])
    np.testing.assert_allclose(z, 0.0, atol=1e-9)  # on the ground plane
    snap = stats.snapshot()["stages"]
    assert {"decode_images", "calibration", "to_messages", "pipeline_model"} <= set(snap)


def test_decoding_started_ahead_gives_the_same_output_and_can_be_cancelled(processor):
    proc, msgs, faults, _, cams = processor
    stamps = dict.fromkeys(cams, STAMP)
    now, _ = proc(STAMP, stamps, msgs)
    ahead = proc.start_decode(msgs)
    assert len(ahead) == len(cams)
    early, _ = proc(STAMP, stamps, msgs, ahead)
    assert faults == [] and all(f.done() for f in ahead)
    assert [(e.class_id, e.score) for e in early.elements] == [(e.class_id, e.score) for e in now.elements]
    # a dropped set: its pending decodes are cancelled (those already running just finish)
    sets = [proc.start_decode(msgs) for _ in range(4)]
    for fut in sets[1:]:
        proc.cancel(fut)
    assert any(f.cancelled() for fut in sets[1:] for f in fut)  # 2 workers, 24 jobs queued
    proc(STAMP, stamps, msgs, sets[0])
    assert faults == []


def test_faults_are_classified_and_skipped(processor):
    proc, msgs, faults, _, cams = processor
    stamps = dict.fromkeys(cams, STAMP)
    bad = dict(msgs, cam_back=CompressedImage(format="jpeg", data=b"\xff\xd8 not a jpeg"))
    bad["cam_back"].header.frame_id = "cam_back"
    assert proc(STAMP, stamps, bad) is None
    unknown_frame = dict(msgs, cam_front=CompressedImage(format="jpeg", data=msgs["cam_front"].data))
    unknown_frame["cam_front"].header.frame_id = "cam_front"
    proc.calib.info["cam_front"].frame_id = "cam_front_optical"  # a frame tf does not know
    try:
        assert proc(STAMP, stamps, unknown_frame) is None
    finally:
        proc.calib.info["cam_front"].frame_id = "cam_front"
    assert [k for k, _ in faults] == ["decode", "missing_transform"]
    assert faults[0][1].startswith("cam_back: undecodable")
    assert "cam_front_optical" in faults[1][1]


def test_fault_kinds_are_the_vocabulary_s():
    from maptr_ros.ros.frame_processor import FAULT_OF_EXCEPTION, UNEXPECTED_FAULT
    from maptr_ros.vocabulary import FAULT_KINDS, SET_FAULT_KINDS

    kinds = [k for _, k in FAULT_OF_EXCEPTION] + [UNEXPECTED_FAULT]
    assert set(kinds) <= set(FAULT_KINDS)
    assert set(SET_FAULT_KINDS) <= set(kinds)  # every set fault has an exception that raises it
