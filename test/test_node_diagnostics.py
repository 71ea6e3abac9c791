"""NodeStats -> DiagnosticArray: levels, rates, stage latencies, faults, waiting list.

NodeStats reads ``time.monotonic``; the tests give it a clock of their own (``clock``), so rates
and fault windows are exact whatever the machine's load."""

import types

import pytest

import maptr_ros.ros.diagnostics as diagnostics
from maptr_ros.ros.camera_sync import CameraSync
from maptr_ros.ros.convert import ns_to_time
from maptr_ros.ros.diagnostics import NodeStats, diagnostics_to_dict, stats_to_msg


class Clock:
    """A monotonic clock that moves only when told (``advance``)."""

    def __init__(self):
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(diagnostics, "time", types.SimpleNamespace(monotonic=c.monotonic))
    return c


def test_snapshot_to_message_and_back(clock):
    stats = NodeStats(["a", "b"])
    for _ in range(5):
        stats.frame("a")
        clock.advance(0.01)
    stats.stage("pipeline_model", 0.1)
    stats.stage("pipeline_model", 0.3)
    stats.count("dropped", 2)
    sync = CameraSync(["a", "b"], "a", slop_ns=1)
    sync.add("a", 0, None)
    sync.add("b", 100, None)  # set 0 given up: b missing
    stats.set_sync(sync.stats)
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "map_node", ns_to_time(0)))
    inputs, inf, faults = d["map_node: inputs"], d["map_node: inference"], d["map_node: faults"]
    assert inputs["rate_hz/a"] == "80.00" and inputs["rate_hz/b"] == "0.00"  # 4 intervals in 0.05 s
    assert inputs["level"] == 1 and inputs["message"] == "no frames from b"
    assert inputs["sets_incomplete"] == "1" and inputs["missing/b"] == "1"
    assert inf["latency_ms/pipeline_model"] == "200.00"
    assert inf["latency_max_ms/pipeline_model"] == "300.00"
    assert inf["dropped"] == "2" and inf["level"] == 1 and inf["message"] == "no output"
    assert faults["level"] == 0 and faults["message"] == "no faults"

    stats.set_waiting(["camera_info of b"])
    stats.fault("decode", "b: undecodable jpeg image (10 bytes)")
    stats.published()
    stats.published()
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "map_node", ns_to_time(0)))
    assert d["map_node: inputs"]["message"] == "waiting for camera_info of b"
    assert d["map_node: faults"]["decode"] == "1" and d["map_node: faults"]["level"] == 1
    assert d["map_node: faults"]["last/decode"].startswith("b: undecodable")
    assert d["map_node: inference"]["published"] == "2"


def test_key_names_are_the_vocabulary_s():
    from maptr_ros.vocabulary import FAULT_KINDS, DiagKey

    stats = NodeStats(["a"])
    stats.stage("decode_images", 0.01)
    stats.fault("wrong_size", "a: 10x10")
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    inputs = d[DiagKey.status_name("n", DiagKey.INPUTS)]
    inf = d[DiagKey.status_name("n", DiagKey.INFERENCE)]
    faults = d[DiagKey.status_name("n", DiagKey.FAULTS)]
    assert {DiagKey.rate("a"), DiagKey.SETS_COMPLETE, DiagKey.WAITING_FOR} <= set(inputs)
    assert {DiagKey.OUTPUT_HZ, *DiagKey.COUNTERS, DiagKey.latency("decode_images")} <= set(inf)
    assert set(FAULT_KINDS) <= set(faults) and faults[DiagKey.last_fault("wrong_size")] == "a: 10x10"


def test_idle_is_ok_faults_warn_only_within_their_window_and_notes_warn(clock):
    stats = NodeStats(["a"], fault_window_s=0.3)
    stats.frame("a")
    stats.set_idle(True)
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    assert d["n: inference"]["level"] == 0 and d["n: inference"]["message"].startswith("idle")
    stats.set_idle(False)
    assert (
        diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))["n: inference"]["level"] == 1
    )

    stats.fault("decode", "a: bad jpeg")
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    assert d["n: faults"]["level"] == 1 and d["n: faults"]["message"] == "decode: 1 in the last 0.3 s"
    assert d["n: faults"]["recent/decode"] == "1" and d["n: faults"]["fault_window_s"] == "0.30"
    clock.advance(0.29)
    assert diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))["n: faults"]["level"] == 1
    clock.advance(0.06)
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    assert (
        d["n: faults"]["level"] == 0 and d["n: faults"]["message"] == "no faults in the last 0.3 s (1 before)"
    )
    assert d["n: faults"]["decode"] == "1" and d["n: faults"]["recent/decode"] == "0"  # the count stays

    for _ in range(3):
        stats.frame("a")
        clock.advance(0.01)
    stats.set_value("motion_compensation", "off: no transform odom -> base_link on /tf")
    stats.set_note("lidar_pose", "tf has base_link -> lidar_top elsewhere")
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    assert (
        d["n: inputs"]["level"] == 1
        and d["n: inputs"]["message"] == "tf has base_link -> lidar_top elsewhere"
    )
    assert d["n: inputs"]["motion_compensation"].startswith("off") and "note/lidar_pose" in d["n: inputs"]
    stats.set_note("lidar_pose", None)
    d = diagnostics_to_dict(stats_to_msg(stats.snapshot(), "n", ns_to_time(0)))
    assert d["n: inputs"]["level"] == 0 and "note/lidar_pose" not in d["n: inputs"]


def test_hardware_id_names_the_model_and_the_rig():
    from maptr_ros.ros.diagnostics import hardware_id

    hid = hardware_id("tiny_synthetic", ["cam_front", "cam_back"])
    assert hid == "model tiny_synthetic on cameras cam_front, cam_back"
    msg = stats_to_msg(NodeStats(["cam_front"]).snapshot(), "n", ns_to_time(0), hid)
    assert {s.hardware_id for s in msg.status} == {hid}
