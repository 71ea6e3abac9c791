"""Lanes that mostly repeat a more confident lane are dropped.

Two rules can find one lane twice: a lane continued across a ped crossing (:mod:`.crossings`)
runs on where the paint stopped, and there the two kerbs alone leave a gap that holds two lanes
(:mod:`.borders`, each with half the confidence). A lane with at least :data:`REPEAT_SHARE` of its
centerline samples within :data:`REPEAT_DISTANCE` of the centerline of a more confident lane is
the same lane: it goes, and links to it go to the lane it repeats.
"""

from __future__ import annotations

from .config import LaneConfig
from .lane import Lane
from .polylines import distance_to_polyline, resample

REPEAT_DISTANCE = 1.0
"""Centerline samples this close [m] to another lane's centerline lie on it (lanes are some 3 m
apart)."""
REPEAT_SHARE = 0.6
"""Share of a lane's samples on a more confident lane that makes it a repeat."""


def repeated_lanes(lanes: list[Lane], cfg: LaneConfig) -> dict:
    """{index of a lane that repeats another: index of the lane it repeats} (the other is kept;
    ties in confidence: the earlier lane is kept)."""
    order = sorted(range(len(lanes)), key=lambda k: -lanes[k].confidence)
    samples = [resample(lane.centerline, cfg.sample_step) for lane in lanes]
    kept: list[int] = []
    out: dict = {}
    for k in order:
        for q in kept:
            if len(samples[q]) < 2 or len(samples[k]) < 2:
                continue
            if (distance_to_polyline(samples[k], samples[q]) <= REPEAT_DISTANCE).mean() >= REPEAT_SHARE:
                out[k] = q
                break
        else:
            kept.append(k)
    return out


def drop_repeats(lanes: list[Lane], keys: list, cfg: LaneConfig) -> tuple:
    """(lanes, keys) without the lanes that repeat another (:func:`repeated_lanes`); a neighbour
    link to a dropped lane goes to the lane it repeats (none where that is the lane itself)."""
    repeats = repeated_lanes(lanes, cfg)
    if not repeats:
        return lanes, keys
    to = {lanes[k].id: lanes[q].id for k, q in repeats.items()}
    out = [lane for k, lane in enumerate(lanes) if k not in repeats]
    for lane in out:
        for side in ("left_neighbor", "right_neighbor"):
            n = to.get(getattr(lane, side), getattr(lane, side))
            setattr(lane, side, 0 if n == lane.id else n)
    return out, [key for k, key in enumerate(keys) if k not in repeats]
