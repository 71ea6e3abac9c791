"""PNG of a training run's curves (loss parts per iteration, mAP per evaluation) from its JSONL log."""

from __future__ import annotations

import json


def read_log(path: str) -> tuple:
    """-> (train records, eval records) of a ``log.jsonl``, by iteration; where a resumed run
    logged an iteration again, the later record wins."""
    train, evals = {}, {}
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            rec = json.loads(line)
            if rec.get("type") == "eval":
                evals[rec["iter"]] = rec
            elif rec.get("type") == "train":
                train[rec["iter"]] = rec
    return [train[k] for k in sorted(train)], [evals[k] for k in sorted(evals)]


def plot_log(log_path: str, png_path: str) -> str:
    """Loss curves (total and the last-layer parts, log scale) and mAP curves side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, evals = read_log(log_path)
    fig, (ax_l, ax_m) = plt.subplots(1, 2, figsize=(12, 4.5))
    if train:
        it = [r["iter"] for r in train]
        keys = ["loss"] + [
            k
            for k in (
                "loss_cls",
                "loss_pts",
                "loss_dir",
                "loss_depth",
                "loss_bev_seg",
                "loss_pv_seg",
                "loss_cls_one2many",
                "loss_pts_one2many",
            )
            if k in train[-1]
        ]
        for k in keys:
            ax_l.plot(it, [r.get(k, float("nan")) for r in train], label=k, lw=2 if k == "loss" else 1)
        ax_l.set_yscale("log")
        ax_l.set_xlabel("iteration")
        ax_l.set_title("training loss")
        ax_l.legend(fontsize=7)
        ax_l.grid(alpha=0.3)
    if evals:
        it = [r["iter"] for r in evals]
        ax_m.plot(it, [100 * r["mAP"] for r in evals], "o-", lw=2, label="mAP")
        for c in evals[-1]["AP_class"]:
            ax_m.plot(it, [100 * r["AP_class"][c] for r in evals], ".--", label=c)
        ax_m.set_ylim(0, 100)
        ax_m.legend(fontsize=8)
    if train:
        ax_m.set_xlim(0, max(r["iter"] for r in train) * 1.02)
    ax_m.set_xlabel("iteration")
    ax_m.set_title("validation AP (official Chamfer metric)")
    ax_m.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return png_path
