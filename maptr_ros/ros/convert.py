"""Map elements <-> ROS messages: ``maptr_msgs/MapElementArray`` and ``visualization_msgs/MarkerArray``.

Elements are :class:`maptr_ros.elements.MapElement` (class id/name, score, points (P, 3) metres,
closed, directed, instance id); colours are the project's one palette
(:func:`maptr_ros.vocabulary.class_color_rgba`). Points are written as ``geometry_msgs/Point`` objects built from Python floats
(``ndarray.tolist()``), never through a per-element array setter.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Point32, Polygon
from maptr_msgs.msg import MapElement as MapElementMsg
from maptr_msgs.msg import MapElementArray
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from maptr_ros.elements import MapElement
from maptr_ros.vocabulary import class_color_rgba


def ns_to_time(stamp_ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time``."""
    return Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))


def time_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds_to_duration(seconds: float) -> Duration:
    ns = max(0, int(round(seconds * 1e9)))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _points(arr: np.ndarray) -> list:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"element points must be (P, 2) or (P, 3), got {a.shape}")
    if a.shape[1] == 2:
        return [Point(x=x, y=y, z=0.0) for x, y in a.tolist()]
    return [Point(x=x, y=y, z=z) for x, y, z in a.tolist()]


def element_points(elements) -> list:
    """``geometry_msgs/Point`` lists of every element, to share between the two output messages."""
    return [_points(e.points) for e in elements]


def elements_to_msg(
    elements,
    stamp: Time,
    frame_id: str,
    class_names,
    model_name: str = "",
    score_threshold: float = 0.0,
    points=None,
    observed_area=None,
) -> MapElementArray:
    """Elements -> ``maptr_msgs/MapElementArray`` (header stamp = the input stamp).

    ``points``: :func:`element_points` of ``elements`` when already built; ``observed_area``:
    (K, 3) polygon of the model's perception range in ``frame_id`` (None: unknown, empty)."""
    points = element_points(elements) if points is None else points
    out = MapElementArray()
    out.header = Header(stamp=stamp, frame_id=frame_id)
    out.model_name = model_name
    out.class_names = list(class_names)
    out.score_threshold = float(score_threshold)
    out.elements = [
        MapElementMsg(
            class_id=int(e.class_id),
            class_name=e.class_name,
            score=float(e.score),
            points=pts,
            closed=bool(e.closed),
            directed=bool(e.directed),
            instance_id=int(e.instance_id),
            track_hits=int(e.hits),
            track_age=int(e.age),
        )
        for e, pts in zip(elements, points)
    ]
    if observed_area is not None:
        out.observed_area = Polygon(
            points=[Point32(x=x, y=y, z=z) for x, y, z in np.asarray(observed_area, np.float64).tolist()]
        )
    return out


def msg_observed_area(msg: MapElementArray) -> np.ndarray:
    """(K, 3) corners of ``observed_area`` (empty (0, 3) when unknown)."""
    return np.array([[p.x, p.y, p.z] for p in msg.observed_area.points], dtype=np.float64).reshape(-1, 3)


def elements_to_markers(
    elements, stamp: Time, frame_id: str, lifetime_s: float = 0.2, line_width: float = 0.15, points=None
) -> MarkerArray:
    """Elements -> ``MarkerArray``: a DELETEALL, then one LINE_STRIP per element.

    Namespace = class name, colour per class (alpha = score, at least 0.3), closed polygons get
    their first point repeated at the end, ``lifetime_s`` 0 = forever. ``points``:
    :func:`element_points` of ``elements`` when already built.
    """
    points = element_points(elements) if points is None else points
    header = Header(stamp=stamp, frame_id=frame_id)
    markers = [Marker(header=header, action=Marker.DELETEALL)]
    lifetime = seconds_to_duration(lifetime_s)
    counters: dict = {}
    for e, pts in zip(elements, points):
        arr = e.points
        if e.closed and len(arr) > 2 and not np.allclose(arr[0], arr[-1]):
            pts = pts + pts[:1]
        r, g, b, _ = class_color_rgba(int(e.class_id), e.class_name)
        idx = counters.get(e.class_name, 0)
        counters[e.class_name] = idx + 1
        m = Marker(
            header=header,
            ns=e.class_name,
            id=idx,
            type=Marker.LINE_STRIP,
            action=Marker.ADD,
            lifetime=lifetime,
            points=pts,
            color=ColorRGBA(r=r, g=g, b=b, a=max(0.3, min(1.0, float(e.score)))),
        )
        m.pose.orientation.w = 1.0
        m.scale.x = float(line_width)
        markers.append(m)
    return MarkerArray(markers=markers)


def msg_to_elements(msg: MapElementArray) -> list[MapElement]:
    """``MapElementArray`` -> :class:`~maptr_ros.elements.MapElement` list (points in the header frame)."""
    return [
        MapElement(
            class_id=int(e.class_id),
            class_name=e.class_name,
            score=float(e.score),
            points=np.array([[p.x, p.y, p.z] for p in e.points], dtype=np.float64).reshape(-1, 3),
            closed=bool(e.closed),
            directed=bool(e.directed),
            instance_id=int(e.instance_id),
            hits=int(e.track_hits),
            age=int(e.track_age),
        )
        for e in msg.elements
    ]
