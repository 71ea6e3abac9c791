"""Box solids of the synthetic world (vehicles as body + cabin, buildings) and their z-buffered
drawing into a camera."""

from __future__ import annotations

import cv2
import numpy as np

from .layout import Building
from .trajectory import Vehicle

SHIFT = 3  # fixed-point bits for cv2 polygon filling


def vehicle_boxes(v: Vehicle) -> list:
    """Body and cabin boxes of a vehicle: list of (8,3) corners in the global frame and colour."""
    L, W, H = v.size
    c, s = np.cos(v.yaw), np.sin(v.yaw)
    R = np.array([[c, -s], [s, c]])
    out = []
    truck = L > 6.5
    parts = [((0.0, L, W, 0.0, 0.55 * H), v.color)]
    if truck:
        parts.append(((0.0, L, W, 0.55 * H, H), tuple(0.8 * np.asarray(v.color) + 40)))
    else:
        parts.append(((-0.08 * L, 0.55 * L, 0.88 * W, 0.55 * H, H), (55.0, 50.0, 45.0)))
    for (cx, l, w, z0, z1), color in parts:
        xy = (
            np.array([[cx + l / 2, w / 2], [cx - l / 2, w / 2], [cx - l / 2, -w / 2], [cx + l / 2, -w / 2]])
            @ R.T
        )
        xy += [v.x, v.y]
        corners = np.concatenate([np.c_[xy, np.full(4, z0)], np.c_[xy, np.full(4, z1)]])
        out.append((corners, np.asarray(color, dtype=np.float32)))
    return out


# faces of a box given corners 0-3 bottom (ccw from above), 4-7 top
_FACES = ((0, 1, 2, 3), (4, 7, 6, 5), (0, 3, 7, 4), (1, 0, 4, 5), (2, 1, 5, 6), (3, 2, 6, 7))


def _clip_near(poly: np.ndarray, near: float = 0.05) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (K,3) to z >= near."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if len(out) >= 3 else np.zeros((0, 3))


def _in_frustum(boxes_cam: list, K: np.ndarray, W: int, H: int, margin: float = 2.0) -> list:
    """The boxes (list of ((8,3) camera-frame corners, colour)) that may cover a pixel. A box whose
    eight corners all lie beyond one side plane of the camera's frustum (widened by ``margin`` px) is
    dropped: every point of its near-clipped faces is a convex combination of those corners, so it
    projects more than ``margin`` px off the image and ``draw_boxes`` would draw nothing of it."""
    if not boxes_cam:
        return boxes_cam
    c = np.stack([b[0] for b in boxes_cam])  # (B,8,3)
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    off = (
        (fx * x + (cx + margin) * z < 0).all(axis=1)
        | (fx * x + (cx - (W - 1) - margin) * z > 0).all(axis=1)
        | (fy * y + (cy + margin) * z < 0).all(axis=1)
        | (fy * y + (cy - (H - 1) - margin) * z > 0).all(axis=1)
    )
    return [b for b, o in zip(boxes_cam, off) if not o]


def draw_boxes(
    boxes_cam: list,
    K: np.ndarray,
    zbuf: np.ndarray,
    rays: np.ndarray,
    image=None,
    light=None,
    ambient: float | None = None,
) -> None:
    """Z-buffered drawing of boxes (list of ((8,3) camera-frame corners, BGR colour)) into ``zbuf``
    (H,W) float32 (inf = empty) and, when given, ``image`` (H,W,3) float32. Faces are shaded
    ``ambient + (1 - ambient) |n . light|`` (``ambient`` None: 0.55 + 0.45 |n . light|)."""
    H, W = zbuf.shape
    faces = np.array(_FACES)
    for corners, color in _in_frustum(boxes_cam, K, W, H):
        z = corners[:, 2]
        if z.max() < 0.05:
            continue
        if z.min() > 0.05:  # entirely in front: cull against the image rectangle
            u = corners[:, 0] / z * K[0, 0] + K[0, 2]
            v = corners[:, 1] / z * K[1, 1] + K[1, 2]
            if u.max() < 0 or u.min() > W - 1 or v.max() < 0 or v.min() > H - 1:
                continue
        pts = corners[faces]  # (6,4,3)
        normals = np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
        outward = np.einsum("fk,fk->f", normals, pts.mean(axis=1) - corners.mean(axis=0))
        normals[outward < 0] *= -1
        offsets = np.einsum("fk,fk->f", normals, pts[:, 0])
        for f in np.flatnonzero(offsets < 0):  # faces turned towards the camera at the origin
            poly = _clip_near(pts[f])
            if len(poly) == 0:
                continue
            uv = poly[:, :2] / poly[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
            x0, y0 = np.floor(np.maximum(uv.min(axis=0), 0)).astype(int)
            x1, y1 = np.ceil(np.minimum(uv.max(axis=0), [W - 1, H - 1])).astype(int)
            if x1 < x0 or y1 < y0:
                continue
            mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
            cv2.fillConvexPoly(
                mask,
                np.round((uv - [x0, y0]) * (1 << SHIFT)).astype(np.int32),
                1,
                lineType=cv2.LINE_8,
                shift=SHIFT,
            )
            denom = rays[y0 : y1 + 1, x0 : x1 + 1] @ normals[f].astype(np.float32)
            depth = np.float32(offsets[f]) / np.where(np.abs(denom) > 1e-9, denom, np.float32(1e-9))
            sub = zbuf[y0 : y1 + 1, x0 : x1 + 1]
            hit = (mask > 0) & (depth > 0) & (depth < sub)
            sub[hit] = depth[hit]
            if image is not None:
                if light is None:
                    shade = 1.0
                elif ambient is None:
                    shade = 0.55 + 0.45 * abs(float(normals[f] @ light))
                else:
                    shade = ambient + (1.0 - ambient) * abs(float(normals[f] @ light))
                image[y0 : y1 + 1, x0 : x1 + 1][hit] = color * shade


def building_box(b: Building) -> tuple:
    """(8,3) corners (bottom ring, then top ring) and colour of a building."""
    corners = np.c_[np.r_[b.corners, b.corners], np.repeat([0.0, b.height], 4)]
    return corners, np.asarray(b.color, np.float32)


def footprint(v: Vehicle, grow_length: float = 1.0, grow_width: float = 1.0) -> np.ndarray:
    """Ground rectangle (4,2) of a vehicle in the global frame, optionally grown."""
    L, W = v.size[0] * grow_length, v.size[1] * grow_width
    c, s = np.cos(v.yaw), np.sin(v.yaw)
    corners = np.array([[L / 2, W / 2], [-L / 2, W / 2], [-L / 2, -W / 2], [L / 2, -W / 2]])
    return corners @ np.array([[c, s], [-s, c]]) + [v.x, v.y]


def _wall_chunks(ring: np.ndarray, max_len: float, max_turn_deg: float) -> list:
    """Split a closed ring (K,2) into straight chunks (start, end) at most ``max_len`` long, cut
    earlier where the ring turns more than ``max_turn_deg`` from the chunk's first direction."""
    cos_max = np.cos(np.deg2rad(max_turn_deg))
    out = []
    i, n = 0, len(ring) - 1
    while i < n:
        d0 = ring[i + 1] - ring[i]
        d0 = d0 / (np.linalg.norm(d0) + 1e-12)
        j = i + 1
        while j < n:
            step = ring[j + 1] - ring[j]
            if np.linalg.norm(ring[j + 1] - ring[i]) > max_len:
                break
            if step @ d0 < cos_max * (np.linalg.norm(step) + 1e-12):
                break
            j += 1
        out.append((ring[i], ring[j]))
        i = j
    return out


def edge_wall_boxes(rings: list, inside, width: float, height: float, color) -> tuple:
    """A low wall standing just outside the edge ``rings`` (list of (K,2) closed rings of the
    polygon ``inside``): boxes (list of ((8,3) global corners, BGR colour)) of straight pieces of at
    most 10 m, and their centres (M,2) for culling by distance."""
    from shapely.geometry import Point

    boxes, centres = [], []
    col = np.asarray(color, np.float32)
    for ring in rings:
        for p, q in _wall_chunks(np.asarray(ring, np.float64), 10.0, 6.0):
            t = q - p
            length = np.linalg.norm(t)
            if length < 1e-3:
                continue
            nrm = np.array([-t[1], t[0]]) / length
            mid = (p + q) / 2
            if inside.contains(Point(*(mid + 0.05 * nrm))):
                nrm = -nrm
            p0, q0 = p - 0.02 * t / length, q + 0.02 * t / length  # slight overlap at joints
            xy = np.array([p0, q0, q0 + width * nrm, p0 + width * nrm])
            corners = np.concatenate([np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, height)]])
            boxes.append((corners, col))
            centres.append(mid)
    return boxes, np.asarray(centres).reshape(-1, 2)
