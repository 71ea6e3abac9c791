"""Configuration of the lanes and the drivable-area grid: one dataclass, one source of truth.

The node's parameters, the tools' options and the tests all take their defaults from
:class:`LaneConfig`; :func:`LaneConfig.check` names the first bad value.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass
class LaneConfig:
    """What to derive and how.

    Attributes:
        enable_lanes: derive lanes (off: no lane work at all).
        enable_drivable: compute the drivable-area grid (off: no grid work at all).
        resolution: grid cell size [m].
        min_lane_width / max_lane_width: two borders this far apart [m] can bound a lane; up to
            twice ``max_lane_width`` apart, two lanes whose divider was missed.
        nominal_lane_width: lane width assumed where a lane runs between a divider and a road
            boundary and no divider-to-divider lane of the frame tells the width [m].
        min_lane_length: shortest lane kept [m].
        sample_step: spacing of the samples along borders and centerlines [m].
        max_angle_deg: largest angle between two borders of one lane (and between neighbours).
        min_score: elements below this score take no part (the pipeline's thresholds apply first).
        link_distance: centerline end points this close link a lane to its successor [m].
        merge_distance: centerline samples this close (and parallel) are one stretch of lane [m].
        crossing_gap: a lane between borders that ends this close before a ped crossing continues
            straight across it (the paint stops there, the lane does not) [m]; 0 = never.
    """

    enable_lanes: bool = True
    enable_drivable: bool = True
    resolution: float = 0.2
    min_lane_width: float = 2.2
    max_lane_width: float = 5.5
    nominal_lane_width: float = 3.5
    min_lane_length: float = 4.0
    sample_step: float = 1.0
    max_angle_deg: float = 25.0
    min_score: float = 0.0
    link_distance: float = 2.0
    merge_distance: float = 0.8
    crossing_gap: float = 5.0

    def check(self) -> LaneConfig:
        """``self`` when every value is usable, else ValueError naming the first bad one."""
        positive = ("resolution", "min_lane_width", "max_lane_width", "nominal_lane_width", "sample_step")
        for name in positive:
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"lanes: {name} must be > 0, got {getattr(self, name)}")
        for name in ("min_lane_length", "link_distance", "merge_distance", "crossing_gap"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"lanes: {name} must be >= 0, got {getattr(self, name)}")
        if self.min_lane_width >= self.max_lane_width:
            raise ValueError(
                f"lanes: min_lane_width {self.min_lane_width} must be below max_lane_width {self.max_lane_width}"
            )
        if not 0.0 < self.max_angle_deg < 90.0:
            raise ValueError(f"lanes: max_angle_deg must lie in (0, 90), got {self.max_angle_deg}")
        if not 0.0 <= self.min_score <= 1.0:
            raise ValueError(f"lanes: min_score must lie in [0, 1], got {self.min_score}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> LaneConfig:
        """A config from ``values`` (unknown keys: ValueError naming them)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"lanes: unknown option(s) {unknown}; known: {sorted(known)}")
        return cls(**values).check()
