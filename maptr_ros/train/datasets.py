"""Training data: samples -> an on-disk frame cache -> model batches with their targets.

Rendering a synthetic frame (or reading a nuScenes one) is far slower than a training step's data
needs, so every frame is prepared once into a cache directory:

``images.npy``  (F, N, H, W, 3) uint8 BGR at the network input size (memory-mapped on read)
``min_depth.npy`` (F, N, fh, fw) float32, ``bev_mask.npy`` (F, 1, bev_h, bev_w) uint8,
``pv_mask.npy`` (F, N, 1, fh, fw) uint8 (the dense targets, see ``targets.py``)
``meta.json``   per frame: token, scene, intrinsics (for the cached size), cam2ego, lidar2ego, vectors
``info.json``   what the cache was built from; a cache is reused only when this matches exactly.

Caches of cache version 1 kept the frame metadata in ``meta.pkl``, a pickle; unpickling can run
code, so such a file is never read: those caches are rebuilt (their ``info.json`` no longer
matches), and ``FrameDataset`` refuses a folder that has only a ``meta.pkl``.

``FrameDataset`` serves cached frames; ``TrainCollate`` turns a list of them into the model batch
plus targets, drawing the permutation subsets afresh every time.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence

import cv2
import numpy as np
import torch
from tqdm import tqdm

from ..model.config import ModelConfig
from ..model.preprocess import collate as collate_inputs
from ..model.preprocess import pad_to_square, preprocess_sample
from .targets import dense_targets, set_targets

CACHE_VERSION = 2  # 2: frame metadata in meta.json (was meta.pkl)
_ARRAYS = ("images", "min_depth", "bev_mask", "pv_mask")
_FRAME_ARRAYS = ("intrinsics", "cam2ego", "lidar2ego")  # float64 arrays of a frame's metadata


def _meta_to_json(frame: dict) -> dict:
    out = dict(frame)
    for k in _FRAME_ARRAYS:
        out[k] = np.asarray(frame[k], np.float64).tolist()
    out["vectors"] = [
        {"cls": int(v["cls"]), "pts": np.asarray(v["pts"], np.float64).tolist()} for v in frame["vectors"]
    ]
    return out


def _meta_from_json(frame: dict) -> dict:
    out = dict(frame)
    for k in _FRAME_ARRAYS:
        out[k] = np.asarray(frame[k], np.float64)
    out["vectors"] = [
        {"cls": int(v["cls"]), "pts": np.asarray(v["pts"], np.float64)} for v in frame["vectors"]
    ]
    return out


def write_frame_meta(cache_dir: str, meta: Sequence[dict]) -> None:
    """``meta.json`` of a cache: ``{"version": CACHE_VERSION, "frames": [...]}`` (arrays as lists)."""
    with open(os.path.join(cache_dir, "meta.json"), "w") as f:
        json.dump({"version": CACHE_VERSION, "frames": [_meta_to_json(m) for m in meta]}, f)


def read_frame_meta(cache_dir: str) -> list[dict]:
    """The per-frame metadata of a cache (arrays back as float64 numpy). Raises ValueError naming
    the folder for a cache whose metadata is a pickle (cache version 1) or unreadable."""
    path = os.path.join(cache_dir, "meta.json")
    if not os.path.exists(path):
        if os.path.exists(os.path.join(cache_dir, "meta.pkl")):
            raise ValueError(
                f"{cache_dir}: frame cache of an older maptr_ros (meta.pkl); a pickle is not read "
                "(unpickling can run code): delete the folder to rebuild the cache"
            )
        raise FileNotFoundError(f"{cache_dir}: not a complete frame cache (no meta.json)")
    try:
        with open(path) as f:
            data = json.load(f)
        if data.get("version") != CACHE_VERSION:
            raise ValueError(f"cache version {data.get('version')}, expected {CACHE_VERSION}")
        return [_meta_from_json(m) for m in data["frames"]]
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise ValueError(
            f"{path}: unreadable frame metadata ({type(e).__name__}: {e}); delete the cache folder to rebuild it"
        ) from None


def cache_info(source: dict, cfg: ModelConfig) -> dict:
    """The identity of a cache: data source description + the model geometry it was built for."""
    geo = {
        k: getattr(cfg, k)
        for k in (
            "input_size",
            "pad_divisor",
            "feat_down_sample",
            "bev_h",
            "bev_w",
            "pc_range",
            "num_classes",
            "img_scale",
        )
    }
    if cfg.pad_square:  # only when on, so the caches of earlier models keep their identity
        geo["pad_square"] = True
    return json.loads(json.dumps({"version": CACHE_VERSION, "source": source, "geometry": geo}))


def _resize_sample(sample: dict, cfg: ModelConfig) -> tuple:
    """Images at the network input size (uint8) and the intrinsics that go with them."""
    w, h = cfg.input_size
    images, ks = [], []
    for im, k in zip(sample["images"], np.asarray(sample["intrinsics"], np.float64)):
        if cfg.pad_square:  # K is unchanged by padding bottom/right
            im = pad_to_square(im)
        h0, w0 = im.shape[:2]
        if (h0, w0) != (h, w):
            im = cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
            k = np.diag([w / w0, h / h0, 1.0]) @ k
        images.append(im)
        ks.append(k)
    return np.stack(images), np.stack(ks)


_WORK = {}


def _prepare_frame(i: int) -> tuple:
    """Render / read frame i of the samples set up in ``_WORK`` -> (row arrays, meta)."""
    s = _WORK["samples"][i]
    cfg = _WORK["cfg"]
    images, ks = _resize_sample(s, cfg)
    row = {"images": images, **dense_targets(s, cfg)}
    meta = {
        "token": s["token"],
        "scene": s.get("scene", ""),
        "intrinsics": ks,
        "cam2ego": np.asarray(s["cam2ego"], np.float64),
        "lidar2ego": np.asarray(s["lidar2ego"], np.float64),
        "vectors": [{"cls": int(v["cls"]), "pts": np.asarray(v["pts"], np.float64)} for v in s["vectors"]],
    }
    return row, meta


def _init_worker(samples, cfg):
    torch.set_num_threads(1)
    _WORK.update(samples=samples, cfg=cfg)


def build_cache(
    samples: Sequence[dict],
    cfg: ModelConfig,
    cache_dir: str,
    source: dict,
    desc: str = "caching frames",
    workers: int = 1,
) -> str:
    """Prepare every sample of ``samples`` (a sequence of DESIGN.md sample dicts) into ``cache_dir``.

    Reuses a complete cache whose ``info.json`` matches; rebuilds anything else (``workers``
    processes render / read frames in parallel). Returns cache_dir.

    The worker processes are started fresh (``spawn``) and get ``samples`` pickled: a fork of a
    process whose other threads (torch's, OpenCV's, a test runner's) hold a lock can hang in the
    child. So a worker costs one interpreter start and a copy of ``samples`` (nuScenes: its
    tables).
    """
    info = cache_info(source, cfg)
    info_path = os.path.join(cache_dir, "info.json")
    if os.path.exists(info_path) and os.path.exists(os.path.join(cache_dir, "meta.json")):
        with open(info_path) as f:
            if json.load(f) == info:
                return cache_dir
    os.makedirs(cache_dir, exist_ok=True)
    for stale in ("info.json", "meta.pkl"):  # info.json first: the cache is incomplete from here on
        if os.path.exists(os.path.join(cache_dir, stale)):
            os.remove(os.path.join(cache_dir, stale))
    num = len(samples)
    if num == 0:
        raise ValueError(f"{cache_dir}: the data source {source} has no samples")
    arrays, meta = {}, []
    if workers > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=(samples, cfg))
        rows = pool.imap(_prepare_frame, range(num), chunksize=4)
    else:
        pool = None
        _init_worker(samples, cfg)
        rows = map(_prepare_frame, range(num))
    try:
        for i, (row, m) in enumerate(tqdm(rows, total=num, desc=desc, unit="frame", dynamic_ncols=True)):
            if not arrays:
                for k in _ARRAYS:
                    arrays[k] = np.lib.format.open_memmap(
                        os.path.join(cache_dir, f"{k}.npy"),
                        mode="w+",
                        dtype=row[k].dtype,
                        shape=(num,) + row[k].shape,
                    )
            for k in _ARRAYS:
                arrays[k][i] = row[k]
            meta.append(m)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
        _WORK.clear()
    for a in arrays.values():
        a.flush()
    write_frame_meta(cache_dir, meta)
    with open(info_path, "w") as f:  # written last: marks the cache complete
        json.dump(info, f, indent=1)
    return cache_dir


class FrameDataset(torch.utils.data.Dataset):
    """Cached frames. Item i -> dict(token, scene, images (N,H,W,3) uint8, intrinsics, cam2ego,
    lidar2ego, vectors, min_depth, bev_mask, pv_mask)."""

    def __init__(self, cache_dir: str, indices: Sequence[int] | None = None, _meta: list | None = None):
        info_path = os.path.join(cache_dir, "info.json")
        if not os.path.exists(info_path):
            raise FileNotFoundError(f"{cache_dir}: not a complete frame cache (no info.json)")
        self.cache_dir = cache_dir
        self.meta = read_frame_meta(cache_dir) if _meta is None else _meta
        self.arrays = {k: np.load(os.path.join(cache_dir, f"{k}.npy"), mmap_mode="r") for k in _ARRAYS}
        self.indices = list(range(len(self.meta))) if indices is None else list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> dict:
        j = self.indices[i]
        item = dict(self.meta[j])
        for k, a in self.arrays.items():
            item[k] = np.array(a[j])
        return item

    def with_gt(self, num_classes: int) -> FrameDataset:
        """Only the frames with at least one GT element of the first ``num_classes`` classes
        (the official ``filter_empty_gt`` of training)."""
        keep = [j for j in self.indices if any(int(v["cls"]) < num_classes for v in self.meta[j]["vectors"])]
        return FrameDataset(self.cache_dir, keep, self.meta)

    def subset(self, n: int) -> FrameDataset:
        """The first n frames spread evenly over the dataset (for quick periodic evaluation)."""
        n = min(n, len(self))
        sel = np.linspace(0, len(self) - 1, n).round().astype(int)
        return FrameDataset(self.cache_dir, [self.indices[k] for k in sel], self.meta)


class ConcatFrames(torch.utils.data.ConcatDataset):
    """Several frame datasets read as one (item i of the first, then of the second, ...): a
    training split made of two caches, e.g. the randomised world plus a share of the fixed one."""

    def __init__(self, parts: Sequence[FrameDataset]):
        super().__init__(parts)
        self.cache_dir = " + ".join(p.cache_dir for p in parts)

    @property
    def parts(self) -> list[FrameDataset]:
        return self.datasets

    def with_gt(self, num_classes: int) -> ConcatFrames:
        return ConcatFrames([p.with_gt(num_classes) for p in self.parts])


class TrainCollate:
    """List of FrameDataset items -> (model inputs dict, targets dict).

    targets: ``per_sample`` list of set targets (labels, orders, labels_one2many, orders_one2many),
    ``min_depth`` (B,N,fh,fw), ``bev_mask`` (B,1,bev_h,bev_w), ``pv_mask`` (B,N,1,fh,fw),
    ``tokens``, ``vectors`` (raw GT, for evaluation).
    """

    def __init__(
        self,
        cfg: ModelConfig,
        perm_mode: str = "v2",
        seed: int = 0,
        augment: Callable[[np.ndarray, np.random.Generator], np.ndarray] | None = None,
    ):
        self.cfg, self.perm_mode, self.augment = cfg, perm_mode, augment
        self.rng = np.random.default_rng(seed)

    def __call__(self, items: Sequence[dict]):
        inputs = []
        for it in items:
            images = it["images"]
            if self.augment is not None:
                images = self.augment(images, self.rng)
            calib = {"intrinsics": it["intrinsics"], "cam2ego": it["cam2ego"], "lidar2ego": it["lidar2ego"]}
            inputs.append(preprocess_sample(list(images), calib, self.cfg, it["token"]))
        targets = {
            "per_sample": [
                set_targets(it["vectors"], self.cfg, self.perm_mode, rng=self.rng) for it in items
            ],
            "min_depth": torch.from_numpy(np.stack([it["min_depth"] for it in items])),
            "bev_mask": torch.from_numpy(np.stack([it["bev_mask"] for it in items])),
            "pv_mask": torch.from_numpy(np.stack([it["pv_mask"] for it in items])),
            "tokens": [it["token"] for it in items],
            "vectors": [it["vectors"] for it in items],
        }
        return collate_inputs(inputs), targets


def photometric_jitter(images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Light per-camera brightness / contrast / colour jitter. images (N,H,W,3) uint8 -> same."""
    x = images.astype(np.float32)
    n = x.shape[0]
    gain = rng.uniform(0.8, 1.2, size=(n, 1, 1, 1)) * rng.uniform(0.92, 1.08, size=(n, 1, 1, 3))
    bias = rng.uniform(-20, 20, size=(n, 1, 1, 1))
    mean = x.mean(axis=(1, 2, 3), keepdims=True)
    x = (x - mean) * gain + mean + bias
    return np.clip(x, 0, 255).astype(np.uint8)


def targets_to(targets: dict, device) -> dict:
    """Move the tensors of a targets dict to ``device``."""
    out = dict(targets)
    out["per_sample"] = [{k: v.to(device) for k, v in t.items()} for t in targets["per_sample"]]
    for k in ("min_depth", "bev_mask", "pv_mask"):
        out[k] = targets[k].to(device)
    return out
