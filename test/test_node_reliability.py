"""Regressions through real DDS: input faults that used to silence the node or slip into
its outputs. The node is started like ``ros2 run`` (ament index), a fault publisher process
(:mod:`maptr_ros.testing.fault_publisher`) sends 6 JPEG cameras at 12 Hz with one fault every
2.5 s, a listener records the outputs; after every fault the outputs must resume."""

import re
import signal

import pytest

from maptr_ros.testing.launch import map_node_params

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EVERY = 30  # frames between faults
FAULT_ORDER = [
    "future_image",
    "future_set",
    "future_tf",
    "bad_quat",
    "corrupt_jpeg",
    "nan_info",
    "clock_back",
]


def output_frames(procs):
    """Frame indices (publisher's numbering) of the /map/elements received."""
    frame_of = {r["stamp_ns"]: r["i"] for r in procs.records("publisher")}
    return sorted(frame_of[r["stamp_ns"]] for r in procs.records("listener") if r["topic"] == "elements")


def last_diagnostics(procs):
    diags = [r["status"] for r in procs.records("listener") if r["topic"] == "diagnostics"]
    assert diags, "no /diagnostics received"
    return diags[-1]


@pytest.mark.timeout(240)
def test_outputs_resume_after_every_input_fault(procs, model_file):
    """A far-future image, frame set and /tf, a clock step back, a non-unit quaternion, a corrupt
    JPEG and a NaN camera_info: each costs at most a few sets, none stops the outputs; each is
    counted."""
    schedule = {EVERY * (k + 1): kind for k, kind in enumerate(FAULT_ORDER)}
    frames = EVERY * (len(FAULT_ORDER) + 1) + 10
    sent = dict(schedule)
    first_corrupt = next(f for f, k in schedule.items() if k == "corrupt_jpeg")
    sent.update(dict.fromkeys(range(first_corrupt, first_corrupt + 6), "corrupt_jpeg"))  # one is decoded
    procs.start_node(*map_node_params(model_file, log_throttle_s=0.2))
    procs.start_listener()
    faults = (f"--fault={k}@{f}" for f, k in sent.items())
    procs.start_publisher("--frames", str(frames), *faults, helper="fault_publisher")
    procs.wait_for(lambda: len(procs.records("publisher")) >= frames, 150, f"{frames} published frames")
    procs.wait_for(
        lambda: output_frames(procs) and output_frames(procs)[-1] >= frames - 10, 20, "last outputs"
    )
    procs.wait_for(
        lambda: int(last_diagnostics(procs)["map_node: inference"].get("time_jumps", 0)) >= 3,
        10,
        "the time jumps counted",
    )
    assert procs.procs["node"].poll() is None, procs.log("node")
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")

    out = output_frames(procs)
    assert out and out[0] < EVERY, out
    assert not any(first_corrupt <= f < first_corrupt + 6 for f in out), out
    for first, kind in schedule.items():
        window = range(first + 10, first + EVERY)
        assert any(f in window for f in out), (kind, first, out)

    log = procs.log("node")
    assert "time jump in the images: cam_back: dropped one frame" in log, log[-3000:]
    assert "time jump in the /tf: map -> base_link: dropped one transform" in log, log[-3000:]
    back = 30 + EVERY * len(FAULT_ORDER) / 12  # the publisher steps back before its first stamp
    step = re.search(
        r"time jump in the images: cam_\w+: time stepped back ([\d.]+) s; synchroniser reset", log
    )
    assert step and float(step[1]) > back, log[-3000:]
    step = re.search(r"in the /tf: map -> base_link: time jumped -([\d.]+) s; history dropped", log)
    assert step and float(step[1]) > back, log[-3000:]
    assert "non-unit quaternion (|q| = 0.58" in log, log[-3000:]
    diag = last_diagnostics(procs)
    faults = diag["map_node: faults"]
    assert int(faults["decode"]) >= 1 and "undecodable jpeg image" in faults["last/decode"], faults
    assert "cam_front_left" in faults["last/decode"]
    assert int(faults["bad_input"]) >= 2 and "cam_front" in faults["last/bad_input"], faults
    assert int(diag["map_node: inference"]["time_jumps"]) >= 3
