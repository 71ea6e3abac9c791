"""The lane type shared by the derivation, the ground truth, the scores and the messages.

Border kinds and lane-change states carry the numbers of ``maptr_msgs/Lane``'s constants.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry import transform_points

KIND_UNKNOWN, KIND_DIVIDER, KIND_DIVIDER_DASHED, KIND_DIVIDER_SOLID, KIND_DIVIDER_DOUBLE, KIND_BOUNDARY = (
    range(6)
)
"""Border kinds: unknown (no border found), a divider of unknown paint, a dashed, solid or double
divider, a road boundary (kerb)."""

CHANGE_UNKNOWN, CHANGE_ALLOWED, CHANGE_FORBIDDEN = range(3)
"""Whether a lane change across a border is allowed."""

STYLE_KINDS = {"dashed": KIND_DIVIDER_DASHED, "solid": KIND_DIVIDER_SOLID, "double": KIND_DIVIDER_DOUBLE}
"""Divider paint style -> border kind."""


def change_across(kind: int) -> int:
    """Lane change across a border of ``kind``: allowed over dashed paint, forbidden over solid or
    double paint and kerbs, unknown otherwise."""
    if kind == KIND_DIVIDER_DASHED:
        return CHANGE_ALLOWED
    if kind in (KIND_DIVIDER_SOLID, KIND_DIVIDER_DOUBLE, KIND_BOUNDARY):
        return CHANGE_FORBIDDEN
    return CHANGE_UNKNOWN


def _empty() -> np.ndarray:
    return np.zeros((0, 3))


@dataclass
class Lane:
    """One lane.

    Attributes:
        id: lane id (> 0; stable across frames where the borders / centerline carry track ids).
        centerline: (N, 3) metres; in driving direction when ``directed``, else in an order chosen
            by :func:`maptr_ros.lanes.borders.orient` (left / right refer to this order).
        left_border / right_border: (L, 3) metres, same order; (0, 3) where no border was found.
        width: median distance between the borders [m] (0 where a border is missing).
        left_kind / right_kind: ``KIND_*``.
        confidence: in [0, 1] (the borders' or the centerline's score; 1.0 for ground truth).
        directed: the point order is the driving direction.
        left_neighbor / right_neighbor: id of the adjacent lane across that border, 0 = none.
        left_change / right_change: ``CHANGE_*`` across that border.
        successors / predecessors: ids of the lanes this one leads to / comes from.
    """

    id: int
    centerline: np.ndarray
    left_border: np.ndarray = field(default_factory=_empty)
    right_border: np.ndarray = field(default_factory=_empty)
    width: float = 0.0
    left_kind: int = KIND_UNKNOWN
    right_kind: int = KIND_UNKNOWN
    confidence: float = 1.0
    directed: bool = False
    left_neighbor: int = 0
    right_neighbor: int = 0
    left_change: int = CHANGE_UNKNOWN
    right_change: int = CHANGE_UNKNOWN
    successors: list = field(default_factory=list)
    predecessors: list = field(default_factory=list)

    @property
    def length(self) -> float:
        """Planar arc length of the centerline [m]."""
        c = np.asarray(self.centerline)
        return float(np.linalg.norm(np.diff(c[:, :2], axis=0), axis=1).sum()) if len(c) > 1 else 0.0


def moved_lane(lane: Lane, matrix) -> Lane:
    """A copy of ``lane`` with its points moved by a 4x4 rigid transform."""

    def move(p):
        return transform_points(matrix, p) if len(p) else np.asarray(p, dtype=np.float64).reshape(0, 3)

    return replace(
        lane,
        centerline=move(lane.centerline),
        left_border=move(lane.left_border),
        right_border=move(lane.right_border),
        successors=list(lane.successors),
        predecessors=list(lane.predecessors),
    )
