"""Ego drives and parked/stopped vehicles in a synthetic layout.

A drive follows lanes (right-hand traffic) with optional lane changes and a turn or straight pass
through the junction; poses are sampled at 12 Hz with a speed profile that slows down in curves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d

from ..dense_gt import resample_by_step
from . import exact
from .layout import STEP, Layout

FRAME_RATE_HZ = 12.0
END_MARGIN = 40.0  # routes stay this far from the ends of the arms [m]


@dataclass
class Vehicle:
    """A box vehicle on the ground: centre (x, y), ``yaw``, ``size`` (length, width, height), BGR colour."""

    x: float
    y: float
    yaw: float
    size: tuple
    color: tuple


def _smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _lane_change_offsets(u: np.ndarray, d0: float, d1: float, rng, u_lo: float, u_hi: float) -> np.ndarray:
    """Lateral offsets at distances ``u`` along the driving direction: d0, then one smooth change to
    d1 that starts and ends inside [u_lo, u_hi]."""
    if d0 == d1:
        return np.full(len(u), d0)
    span = u_hi - u_lo
    length = min(rng.uniform(25.0, 45.0), 0.8 * span)
    start = rng.uniform(u_lo, u_hi - length)
    return d0 + (d1 - d0) * _smoothstep((u - start) / length)


def _maybe_neighbour(i: int, n: int, rng, p: float = 0.5) -> int:
    if n < 2 or rng.random() > p:
        return i
    return int(np.clip(i + rng.choice([-1, 1]), 0, n - 1))


def plan_route(layout: Layout, rng) -> tuple:
    """A route polyline (K,2) at STEP spacing and the arc length of its junction point (or None)."""
    if layout.kind == "road":
        arm = layout.arms[0]
        fwd = bool(rng.random() < 0.5)
        n = arm.n_fwd if fwd else arm.n_bwd
        i1 = int(rng.integers(n))
        i0 = _maybe_neighbour(i1, n, rng)
        s = np.arange(len(arm.ref)) * STEP
        keep = (s >= END_MARGIN) & (s <= arm.length - END_MARGIN)
        u = s[keep] - s[keep][0] if fwd else s[keep][-1] - s[keep]  # distance driven
        d = _lane_change_offsets(u, arm.lane_offset(fwd, i0), arm.lane_offset(fwd, i1), rng, 0.0, u.max())
        pts = arm.ref[keep] + arm.normal[keep] * d[:, None]
        return (pts if fwd else pts[::-1]), None
    connectors = [lane for lane in layout.lanes.values() if lane.is_connector]
    conn = connectors[int(rng.integers(len(connectors)))]
    src, dst = conn.predecessors[0], conn.successors[0]
    a, i_end = int(src[1 : src.index("b")]), int(src[src.index("b") + 1 :])
    b, j0 = int(dst[1 : dst.index("f")]), int(dst[dst.index("f") + 1 :])
    arm_a, arm_b = layout.arms[a], layout.arms[b]
    i0 = _maybe_neighbour(i_end, arm_a.n_bwd, rng, 0.4)
    j1 = _maybe_neighbour(j0, arm_b.n_fwd, rng, 0.3)
    na = int(round((arm_a.length - END_MARGIN) / STEP)) + 1
    nb = int(round((arm_b.length - END_MARGIN) / STEP)) + 1
    sa = np.arange(na) * STEP
    sb = np.arange(nb) * STEP
    # lane changes end 15 m before the junction (inbound: driving towards s = 0) and start 15 m after it
    da = _lane_change_offsets(
        sa[-1] - sa, arm_a.lane_offset(False, i0), arm_a.lane_offset(False, i_end), rng, 0.0, sa[-1] - 15.0
    )
    db = _lane_change_offsets(sb, arm_b.lane_offset(True, j0), arm_b.lane_offset(True, j1), rng, 15.0, sb[-1])
    part_a = (arm_a.ref[:na] + arm_a.normal[:na] * da[:, None])[::-1]
    part_b = arm_b.ref[:nb] + arm_b.normal[:nb] * db[:, None]
    conn_pts = np.asarray(conn.line.coords)
    pts = np.concatenate([part_a[:-1], conn_pts, part_b[1:]])
    return resample_by_step(pts, STEP), (na - 1) * STEP


def _curvature(pts: np.ndarray) -> np.ndarray:
    d1 = np.gradient(pts, axis=0)
    d2 = np.gradient(d1, axis=0)
    num = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    return num / np.maximum(exact.cube(np.linalg.norm(d1, axis=1)), 1e-9)


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    return exact.moving_average(x, n)


def sample_drive(route: np.ndarray, junction_s, n_frames: int, rng, hz: float = FRAME_RATE_HZ) -> np.ndarray:
    """Ego poses (F,3) = (x, y, yaw) along ``route`` at ``hz``; the speed slows down in curves."""
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    s_route = np.concatenate([[0.0], np.cumsum(seg)])
    total = s_route[-1]
    kappa = _moving_average(_curvature(route), 9)
    v0 = rng.uniform(3.0, 12.0)
    v_turn = minimum_filter1d(np.minimum(v0, np.sqrt(2.0 / np.maximum(kappa, 1e-6))), 41, mode="nearest")
    v_max = np.maximum(_moving_average(v_turn, 41), 1.5)  # <= 2 m/s^2 lateral, smooth braking
    # distance of the drive with v0 as an upper bound
    dist = v0 * (n_frames - 1) / hz
    if junction_s is None:
        lo, hi = 0.0, total - dist
    else:
        lo, hi = max(0.0, junction_s - dist - 35.0), min(total - dist, junction_s + 35.0)
    if hi < lo:
        raise ValueError(f"route of {total:.0f} m is too short for {n_frames} frames at {v0:.1f} m/s")
    s = rng.uniform(lo, hi)
    out = []
    dt = 1.0 / hz
    for _ in range(n_frames):
        out.append(s)
        for _ in range(4):
            s = min(s + np.interp(s, s_route, v_max) * dt / 4, total)
    s = np.asarray(out)
    x = np.interp(s, s_route, route[:, 0])
    y = np.interp(s, s_route, route[:, 1])
    ahead = np.minimum(s + 1.5, total)
    behind = np.maximum(s - 1.5, 0.0)
    dx = np.interp(ahead, s_route, route[:, 0]) - np.interp(behind, s_route, route[:, 0])
    dy = np.interp(ahead, s_route, route[:, 1]) - np.interp(behind, s_route, route[:, 1])
    return np.stack([x, y, exact.arctan2(dy, dx)], axis=1)


def place_vehicles(layout: Layout, poses: np.ndarray, rng, density: float | None = None) -> list:
    """Stopped / parked vehicles on lanes near the drive, kept clear of the ego path."""
    if density is None:
        density = rng.uniform(0.0, 0.12)  # vehicles per metre of lane near the drive
    lanes = [lane for lane in layout.lanes.values() if not lane.is_connector]
    centre = poses[:, :2].mean(axis=0)
    radius = np.linalg.norm(poses[:, :2] - centre, axis=1).max() + 45.0
    path = poses[:, :2]
    out = []
    for lane in lanes:
        pts = np.asarray(lane.line.coords)
        near = np.linalg.norm(pts - centre, axis=1) < radius
        if not near.any():
            continue
        n = rng.poisson(density * near.sum() * STEP)
        idx = np.flatnonzero(near)
        for k in rng.choice(idx, size=min(n, len(idx)), replace=False):
            if k == 0 or k >= len(pts) - 1:
                continue
            p = pts[k]
            if np.linalg.norm(path - p, axis=1).min() < 6.0:
                continue
            if any(np.hypot(v.x - p[0], v.y - p[1]) < 7.0 for v in out):
                continue
            t = pts[k + 1] - pts[k - 1]
            size = (rng.uniform(3.8, 5.2), rng.uniform(1.7, 2.0), rng.uniform(1.4, 1.9))
            if rng.random() < 0.1:
                size = (rng.uniform(7.0, 11.0), 2.5, rng.uniform(2.8, 3.4))
            color = tuple(float(c) for c in rng.uniform(20, 230, 3))
            out.append(Vehicle(float(p[0]), float(p[1]), exact.arctan2(t[1], t[0]), size, color))
    return out
