"""Run a model over cached frames and score it with the official Chamfer AP metric."""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from ..model.config import ModelConfig
from .datasets import FrameDataset, TrainCollate


@torch.no_grad()
def predict_frames(
    model: torch.nn.Module,
    dataset: FrameDataset,
    cfg: ModelConfig,
    batch_size: int = 4,
    device="cpu",
    bf16: bool = False,
    progress: bool = True,
) -> tuple:
    """Inference over every frame of ``dataset``.

    Returns (preds {token: [(cls, score, pts (P,code) metres)]}, gts {token: [(cls, pts (n,code))]}),
    code = ``cfg.code_size`` (3: 3-D maps, scored in 3-D).
    """
    from ..model import decode

    was_training = model.training
    model.eval()
    collate = TrainCollate(cfg, seed=0)
    preds, gts = {}, {}
    code = cfg.code_size
    order = range(0, len(dataset), batch_size)
    for start in tqdm(
        order, desc="evaluating", unit="batch", disable=not progress, dynamic_ncols=True, leave=False
    ):
        items = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
        inputs, targets = collate(items)
        inputs = {k: v.to(device) for k, v in inputs.items()}
        with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16, enabled=bf16):
            out = model(**inputs)
        cls, pts = out["cls"][-1].float(), out["pts"][-1].float()
        for tok, vecs, pred in zip(targets["tokens"], targets["vectors"], decode(cls, pts, cfg)):
            preds[tok] = [
                (int(l), float(s), np.asarray(p)[:, :code])
                for l, s, p in zip(pred.labels, pred.scores, pred.pts)
            ]
            gts[tok] = [
                (int(v["cls"]), np.asarray(v["pts"])[:, :code])
                for v in vecs
                if int(v["cls"]) < cfg.num_classes
            ]
    model.train(was_training)
    return preds, gts


def score(preds: dict, gts: dict, cfg: ModelConfig) -> dict:
    """Official metric: dict(AP {class: {thr: ap}}, AP_class {class: ap}, mAP)."""
    from ..eval.chamfer_ap import evaluate

    return evaluate(gts, preds, list(cfg.class_names), code_size=cfg.code_size)


def evaluate_model(
    model,
    dataset: FrameDataset,
    cfg: ModelConfig,
    batch_size: int = 4,
    device="cpu",
    bf16: bool = False,
    progress: bool = True,
    limit: int | None = None,
) -> dict:
    """Predict and score; ``limit`` evaluates an evenly spread subset of that many frames."""
    ds = dataset.subset(limit) if limit else dataset
    preds, gts = predict_frames(model, ds, cfg, batch_size, device, bf16, progress)
    metrics = score(preds, gts, cfg)
    metrics["num_frames"] = len(ds)
    return metrics


def format_table(metrics: dict) -> str:
    """Per-class x threshold table (AP in percent) as plain text / markdown."""
    ap = metrics["AP"]
    classes = list(ap)
    thrs = sorted({t for c in classes for t in ap[c]}, key=float)
    lines = [
        "| class | " + " | ".join(f"AP@{float(t):g}m" for t in thrs) + " | AP |",
        "|---|" + "---|" * (len(thrs) + 1),
    ]
    for c in classes:
        lines.append(
            f"| {c} | "
            + " | ".join(f"{100 * ap[c][t]:.1f}" for t in thrs)
            + f" | {100 * metrics['AP_class'][c]:.1f} |"
        )
    lines.append("| **mAP** | " + " | ".join("" for _ in thrs) + f" | **{100 * metrics['mAP']:.1f}** |")
    return "\n".join(lines)
