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


HOUR_MS = 3_600_000


def play(sync, frames_ms, cams=CAMS):
    """Every camera at each stamp of ``frames_ms`` (in camera order); the completed sets' stamps (ms)."""
    out = []
    for t in frames_ms:
        for c in cams:
            out += feed(sync, c, t)
    return [fs.stamp_ns // MS for fs in out]


@pytest.mark.parametrize("cam", CAMS)
def test_one_frame_stamped_far_in_the_future_loses_only_its_set(cam):
    """Regression: one image stamped +1 h made every later frame of that camera 'out of
    order', so no set ever completed again."""
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    assert play(sync, [0, 100, 200]) == [0, 100, 200]
    before = play(sync, [300], [c for c in CAMS if c != cam])
    assert feed(sync, cam, 300 + HOUR_MS) == []
    after = play(sync, [400, 500, 600])
    assert before == [] and after == [400, 500, 600]
    assert sync.stats.time_jumps == 1 and "dropped one frame" in sync.stats.last_jump
    assert cam in sync.stats.last_jump and sync.pending() == 0


@pytest.mark.parametrize("order", [CAMS, CAMS[::-1]])
def test_a_whole_frame_set_stamped_far_in_the_future_costs_at_most_itself(order):
    """Every camera's frame of one set an hour ahead (a wrong clock for one exposure): that set
    opens nothing (no output stamped an hour ahead), every later set completes as if it had not
    been there, whichever camera comes first."""
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    assert play(sync, [0, 100, 200], order) == [0, 100, 200]
    assert play(sync, [300 + HOUR_MS], order) == []  # never an output stamped an hour ahead
    assert play(sync, [400, 500, 600], order) == [400, 500, 600]
    assert sync.stats.time_jumps == len(CAMS) and "dropped one frame" in sync.stats.last_jump
    assert sync.stats.incomplete == 0 and sync.pending() == 0


def test_clock_step_back_resets_and_sets_resume():
    """A bag played in a loop: every camera steps back 10 s; the synchroniser resets once, and
    the frames still in flight from the old timeline do not trigger a second reset."""
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    assert play(sync, [10_000, 10_100, 10_200]) == [10_000, 10_100, 10_200]
    out = feed(sync, "front", 0) + feed(sync, "left", 10_300)  # left: last frame of the old loop
    out += feed(sync, "right", 0) + feed(sync, "left", 0)
    assert [fs.stamp_ns // MS for fs in out] == [0]
    assert play(sync, [100, 200]) == [100, 200]
    assert sync.stats.time_jumps == 1 and "stepped back 10.200 s" in sync.stats.last_jump


def test_forward_step_of_every_camera_needs_no_reset():
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    assert play(sync, [0, 100]) == [0, 100]
    # the first set after the step could be an outlier: not opened; the stream then goes on
    assert play(sync, [60_000, 60_100, 60_200]) == [60_100, 60_200]
    assert sync.stats.time_jumps == 0 and sync.pending() == 0


def test_small_reordering_is_not_a_jump():
    sync = CameraSync(CAMS, "front", slop_ns=20 * MS)
    play(sync, [0, 100, 200])
    assert feed(sync, "left", 150) == []  # late by half a second at most: dropped as out of order
    assert sync.stats.out_of_order == 1 and sync.stats.time_jumps == 0
    assert play(sync, [300]) == [300]
    with pytest.raises(ValueError, match="jump_ns"):
        CameraSync(CAMS, "front", slop_ns=20 * MS, jump_ns=10 * MS)
