"""CameraSync: anchor-triggered sets within a slop, bounded pending sets, counted give-ups."""

import pytest

from maptr_ros.ros.camera_sync import CameraSync

CAMS = ["front", "left", "right"]
MS = 1_000_000


def feed(sync, cam, t_ms):
    return sync.add(cam, t_ms * MS, f"{cam}@{t_ms}")


def test_complete_set_any_arrival_order_closest_frame_wins():
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    assert feed(sync, "left", 95) == []
    assert feed(sync, "left", 103) == []
    assert feed(sync, "front", 100) == []  # right still missing
    (fs,) = feed(sync, "right", 110)
    assert fs.stamp_ns == 100 * MS
    assert fs.items == {"front": "front@100", "left": "left@103", "right": "right@110"}
    assert fs.stamps_ns["left"] == 103 * MS
    assert sync.stats.complete == 1 and sync.stats.incomplete == 0 and sync.pending() == 0


def test_frame_outside_slop_makes_set_incomplete():
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    feed(sync, "left", 100)
    feed(sync, "front", 100)
    assert feed(sync, "right", 130) == []  # too late for 100: hopeless
    assert sync.stats.incomplete == 1 and sync.stats.missing == {"right": 1}
    assert sync.pending() == 0


def test_stopped_camera_bounded_pending_and_counted():
    sync = CameraSync(CAMS, "front", slop_ns=10 * MS, max_pending=2)
    sets = []
    for i in range(10):
        t = 100 * i
        sets += feed(sync, "front", t) + feed(sync, "left", t)
        if i < 3:
            sets += feed(sync, "right", t)  # then the right camera stops
    assert [s.stamp_ns for s in sets] == [0, 100 * MS, 200 * MS]
    assert sync.pending() == 2  # bounded
    assert sync.stats.incomplete == 10 - 3 - 2
    assert sync.stats.missing == {"right": 5}


def test_newer_complete_set_gives_up_older_pending():
    sync = CameraSync(["a", "b"], "a", slop_ns=5 * MS)
    feed(sync, "a", 0)
    feed(sync, "a", 100)
    (fs,) = feed(sync, "b", 100)
    assert fs.stamp_ns == 100 * MS
    assert sync.stats.incomplete == 1 and sync.stats.missing == {"b": 1}


def test_out_of_order_and_bad_arguments():
    sync = CameraSync(CAMS, "front", slop_ns=MS)
    feed(sync, "left", 10)
    assert feed(sync, "left", 5) == []
    assert sync.stats.out_of_order == 1
    with pytest.raises(KeyError, match="unknown camera"):
        feed(sync, "rear", 1)
    with pytest.raises(ValueError, match="anchor"):
        CameraSync(CAMS, "rear", slop_ns=1)
    with pytest.raises(ValueError, match="unique"):
        CameraSync(["a", "a"], "a", slop_ns=1)


def test_waits_for_a_closer_frame_before_completing():
    """Slop larger than half a period: the previous frame matches but the next one is closer."""
    sync = CameraSync(["a", "b"], "a", slop_ns=100 * MS)
    for t in (0, 83, 166):
        feed(sync, "b", t)
    feed(sync, "a", 0)
    feed(sync, "a", 83)
    feed(sync, "a", 166)  # sets 0, 83, 166 complete as they come
    assert sync.stats.complete == 3
    assert feed(sync, "a", 250) == []  # b@166 is within slop, but b@250 is expected
    (fs,) = feed(sync, "b", 250)
    assert fs.stamps_ns["b"] == 250 * MS and sync.stats.incomplete == 0


def test_known_period_completes_without_waiting():
    """A camera 40 ms before the anchor (period 100 ms): its next frame cannot be closer."""
    sync = CameraSync(["a", "b"], "a", slop_ns=50 * MS)
    out = []
    for i in range(5):
        out += feed(sync, "b", 100 * i - 40)
        out += feed(sync, "a", 100 * i)
    assert [f.stamp_ns for f in out][-3:] == [200 * MS, 300 * MS, 400 * MS]
    assert all(f.stamps_ns["b"] == f.stamp_ns - 40 * MS for f in out)
