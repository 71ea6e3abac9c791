"""Model evaluation beside the trainer's: an engine's predictions over cached frames in the
metric's format (:func:`predict_frames_engine`) and BEV pictures of predictions next to the GT
(:func:`save_pictures`). The command ``maptr-eval-model`` is :mod:`maptr_ros.tools.eval_model`."""

from __future__ import annotations

import os

import numpy as np

from .datasets import FrameDataset, TrainCollate

SPLITS = ("train", "val", "holdout")
"""The synthetic world's splits (``holdout``: the style holdout of the randomised world)."""


def save_pictures(out_dir: str, preds: dict, gts: dict, cfg, count: int, thr: float) -> list:
    """BEV pictures (GT vs predictions) of ``count`` evenly spread samples -> their paths."""
    from ..elements import MapElement
    from ..viz import bev as viz_bev

    tokens = list(gts)
    if not tokens or count <= 0:
        return []
    paths = []
    for k in np.linspace(0, len(tokens) - 1, min(count, len(tokens))).round().astype(int):
        tok = tokens[k]
        path = os.path.join(out_dir, f"bev_{k:04d}.png")
        names = list(cfg.class_names)  # the pictures take MapElements (metric tuples -> elements)
        viz_bev.save_bev_png(
            path,
            [MapElement.make(c, p, 1.0, names) for c, p in gts[tok]],
            [MapElement.make(c, p, s, names) for c, s, p in preds[tok]],
            class_names=list(cfg.class_names),
            title=tok,
            score_threshold=thr,
            pc_range=cfg.pc_range,
        )
        paths.append(path)
    return paths


def predict_frames_engine(engine, dataset: FrameDataset, cfg, device="cpu", progress: bool = True) -> tuple:
    """:func:`~maptr_ros.train.evaluation.predict_frames` through an engine (``engine(batch) ->
    (cls (1,V,C), pts (1,V,P,code))``, :mod:`maptr_ros.engines`), one frame per call: the same
    inputs (``TrainCollate``, no augmentation), the same decode and output format."""
    from tqdm import tqdm

    from ..model import decode

    collate = TrainCollate(cfg, seed=0)
    preds, gts = {}, {}
    code = cfg.code_size
    for i in tqdm(range(len(dataset)), desc="evaluating", unit="frame", disable=not progress, leave=False):
        inputs, targets = collate([dataset[i]])
        cls, pts = engine({k: v.to(device) for k, v in inputs.items()})
        tok, vecs = targets["tokens"][0], targets["vectors"][0]
        pred = decode(cls.float(), pts.float(), cfg)[0]
        preds[tok] = [
            (int(l), float(s), np.asarray(p)[:, :code]) for l, s, p in zip(pred.labels, pred.scores, pred.pts)
        ]
        gts[tok] = [
            (int(v["cls"]), np.asarray(v["pts"])[:, :code]) for v in vecs if int(v["cls"]) < cfg.num_classes
        ]
    return preds, gts
