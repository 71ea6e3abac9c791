"""The official MapTR JSON files: evaluation GT and prediction results.

GT (``nuscenes_map_anns_val.json``)::

    {"GTs": [{"sample_token": str,
              "vectors": [{"pts": [[x, y], ...], "pts_num": int, "cls_name": str, "type": int}]}]}

Results (``nuscmap_results.json``)::

    {"meta": {...}, "results": [{"sample_token": str,
              "vectors": [{"pts": [[x, y], ...], "pts_num": int, "cls_name": str, "type": int,
                           "confidence_level": float}]}]}

Points are metres in the 2-D LiDAR frame; ``type`` is the class id (index into the class
names). The readers return the dicts :func:`maptr_ros.eval.chamfer_ap.evaluate` takes (in file
order) and raise ``ValueError`` naming the file and the problem for anything malformed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from ..vocabulary import CLASS_NAMES


def _load(path: str, top_key: str) -> dict:
    try:
        with open(path) as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise ValueError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get(top_key), list):
        raise ValueError(f"{path}: expected a JSON object with a list under {top_key!r}")
    return data


def _points(path: str, where: str, vec: dict, min_pts: int, code: int = 2) -> np.ndarray:
    try:
        pts = np.asarray(vec["pts"], dtype=np.float64)
    except KeyError:
        raise ValueError(f"{path}: {where} has no 'pts'") from None
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {where} 'pts' is not a list of numbers") from None
    if pts.size == 0:
        pts = pts.reshape(0, code)
    if pts.ndim != 2 or pts.shape[1] < code:
        what = "[x, y]" if code == 2 else "[x, y, z]"
        raise ValueError(f"{path}: {where} 'pts' must be a list of {what} points, got shape {pts.shape}")
    if len(pts) < min_pts:
        raise ValueError(f"{path}: {where} has {len(pts)} point(s), needs at least {min_pts}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{path}: {where} 'pts' holds non-finite values")
    return pts[:, :code]


def _entries(path: str, data: dict, top_key: str):
    seen = set()
    for i, entry in enumerate(data[top_key]):
        if not isinstance(entry, dict) or "sample_token" not in entry:
            raise ValueError(f"{path}: {top_key}[{i}] has no 'sample_token'")
        token = entry["sample_token"]
        if token in seen:
            raise ValueError(f"{path}: sample_token {token!r} appears twice")
        seen.add(token)
        vectors = entry.get("vectors", [])
        if not isinstance(vectors, list):
            raise ValueError(f"{path}: 'vectors' of sample {token!r} is not a list")
        yield token, vectors


def _type(path: str, where: str, vec: dict) -> int:
    try:
        cls = int(vec["type"])
    except (KeyError, TypeError, ValueError, OverflowError):
        raise ValueError(f"{path}: {where} has no integer 'type' (class id)") from None
    if cls < 0:
        raise ValueError(f"{path}: {where} has the negative class id {cls} ('type')")
    return cls


def _vectors(path: str, data: dict, top_key: str, what: str):
    """-> per sample (token, [(where, vec, cls), ...]) with every vector checked to be an object
    holding an integer class id."""
    for token, vectors in _entries(path, data, top_key):
        items = []
        for j, vec in enumerate(vectors):
            where = f"{what} vector {j} of sample {token!r}"
            if not isinstance(vec, dict):
                raise ValueError(f"{path}: {where} is not an object")
            items.append((where, vec, _type(path, where, vec)))
        yield token, items


def read_gt_json(path: str, code: int = 2) -> tuple[dict, dict]:
    """-> (gts ``{token: [(cls, pts (n, code))]}``, names ``{cls: cls_name}`` seen in the file);
    ``code`` 3 reads (x, y, z) points (3-D maps)."""
    gts, names = {}, {}
    for token, items in _vectors(path, _load(path, "GTs"), "GTs", "GT"):
        for _, vec, cls in items:
            name = vec.get("cls_name")
            if name is not None and names.setdefault(cls, name) != name:
                raise ValueError(f"{path}: class id {cls} is named both {names[cls]!r} and {name!r}")
        gts[token] = [(cls, _points(path, where, vec, 2, code)) for where, vec, cls in items]
    return gts, names


def read_results_json(path: str, code: int = 2) -> tuple[dict, dict]:
    """-> (preds ``{token: [(cls, score, pts (n, code))]}``, meta). Vectors under 2 points are kept
    (the metric skips them, like the official code)."""
    data = _load(path, "results")
    preds = {}
    for token, items in _vectors(path, data, "results", "result"):
        out = []
        for where, vec, cls in items:
            try:
                score = float(vec["confidence_level"])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"{path}: {where} has no numeric 'confidence_level'") from None
            if not (math.isfinite(score) and 0.0 <= score <= 1.0):
                raise ValueError(
                    f"{path}: {where} has confidence_level {score!r}, expected a finite number in [0, 1]"
                )
            out.append((cls, score, _points(path, where, vec, 0, code)))
        preds[token] = out
    return preds, data.get("meta") or {}


def check_class_ids(path: str, preds: Mapping[str, list], class_names: Sequence[str]) -> None:
    """Raise ValueError naming ``path`` and the entry for a prediction whose class id has no name in
    ``class_names`` (``preds`` as :func:`read_results_json` returns them, vectors in file order)."""
    for token, items in preds.items():
        for j, (cls, _, _) in enumerate(items):
            if not 0 <= cls < len(class_names):
                raise ValueError(
                    f"{path}: result vector {j} of sample {token!r} has class id {cls}, unknown to the "
                    f"{len(class_names)} classes {list(class_names)}"
                )


def _vector_json(cls: int, pts: np.ndarray, class_names: Sequence[str]) -> dict:
    pts = np.asarray(pts, dtype=np.float64)[:, :3]  # 2-D points as they are; 3-D maps keep z
    if not 0 <= int(cls) < len(class_names):
        raise ValueError(f"class id {cls} outside the {len(class_names)} class names {list(class_names)}")
    return {
        "pts": pts.tolist(),
        "pts_num": int(len(pts)),
        "cls_name": class_names[int(cls)],
        "type": int(cls),
    }


def _write(path: str, data: dict) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh)
    os.replace(tmp, path)


def gt_json(samples: Iterable[tuple[str, list]], class_names: Sequence[str] = CLASS_NAMES) -> dict:
    """GT document from ``(token, vectors)`` pairs; vectors are sample ``vectors`` dicts
    (``{"cls", "pts"}``) or ``(cls, pts)`` tuples."""
    gts = []
    for token, vectors in samples:
        vec_json = []
        for v in vectors:
            cls, pts = (v["cls"], v["pts"]) if isinstance(v, Mapping) else v
            vec_json.append(_vector_json(cls, pts, class_names))
        gts.append({"sample_token": token, "vectors": vec_json})
    return {"GTs": gts}


def write_gt_json(
    path: str, samples: Iterable[tuple[str, list]], class_names: Sequence[str] = CLASS_NAMES
) -> None:
    """Write the official GT JSON (see :func:`gt_json`)."""
    _write(path, gt_json(samples, class_names))


def write_results_json(
    path: str, preds: Mapping[str, list], class_names: Sequence[str] = CLASS_NAMES, meta: dict | None = None
) -> None:
    """Write the official results JSON from ``{token: [(cls, score, pts (n, 2))]}``."""
    results = []
    for token, items in preds.items():
        vecs = []
        for cls, score, pts in items:
            v = _vector_json(cls, pts, class_names)
            v["confidence_level"] = float(score)
            vecs.append(v)
        results.append({"sample_token": token, "vectors": vecs})
    meta = (
        dict(meta)
        if meta
        else {
            "use_camera": True,
            "use_lidar": False,
            "use_radar": False,
            "use_map": False,
            "use_external": False,
        }
    )
    _write(path, {"meta": meta, "results": results})
