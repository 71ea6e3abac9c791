"""Peak memory and time of one training step of the map decoder per self-attention mode.

    .venv/bin/python bench/self_attention_memory.py [--queries 50 75 100 125 150] [--layers 6]
        [--threads 2] [--explicit]

The MapTRv2 paper's table "memory vs number of instance queries": vanilla self-attention over
all N x 20 queries against the decoupled (inter-instance + intra-instance) and inter-only modes,
with the r50_nusc decoder (256 dims, 8 heads, 6 layers, BEV 200x100, batch 1): forward and
backward of decoder + heads. Each measurement runs in a forked process; peak memory is the growth
of the process's peak resident set during the first step (``ru_maxrss``), time the median of
the next ``--repeats`` steps.
``--explicit`` materialises the attention weights (``need_weights=True``, as the original mmcv
code did); by default PyTorch's fused attention is used, which does not store the N*P x N*P
matrix, so the vanilla mode's memory grows far less than in the paper while its time still grows
quadratically. Numbers are printed, not asserted.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch
from machine import print_machine

from maptr_ros.testing.forked import run_forked

MODES = ("vanilla", "decoupled", "inter")


def _explicit_forward(self, x, pos, attn_mask=None):
    qk = x + pos
    out = self.attn(qk, qk, x, attn_mask=attn_mask, need_weights=True, average_attn_weights=False)[0]
    return x + self.proj_drop(out)


def _measure(mode, n, layers, threads, explicit, repeats, queue):
    torch.set_num_threads(threads)
    from maptr_ros.model import attention, build_model, get_config

    if explicit:
        attention.SelfAttention.forward = _explicit_forward
    cfg = get_config(
        "r50_nusc",
        self_attn_mode=mode,
        num_layers=layers,
        num_vec_one2one=n,
        num_vec_one2many=0,
        one2many=False,
        max_num=min(50, n * 3),
    )
    model = build_model(cfg).train()
    bev = torch.randn(1, cfg.embed_dims, cfg.bev_h, cfg.bev_w, requires_grad=True)

    def step():
        cls, pts = model.decode_queries(bev, n, None)
        (cls.float().sum() + pts.float().sum()).backward()
        model.zero_grad(set_to_none=True)
        bev.grad = None

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    step()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    queue.put((peak / 1024.0, statistics.median(times)))


def measure(mode, n, layers, threads, explicit, repeats=3):
    """(peak MB, seconds) of one decoder training step in a fresh forked process."""
    return run_forked(_measure, mode, n, layers, threads, explicit, repeats)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--queries", type=int, nargs="+", default=[50, 75, 100, 125, 150])
    ap.add_argument("--layers", type=int, default=6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--explicit", action="store_true", help="materialise attention weights")
    ap.add_argument("--repeats", type=int, default=3, help="timed steps (median) after the first")
    ap.add_argument("--png", default=None, help="also draw memory and time vs N into this PNG")
    args = ap.parse_args(argv)
    print_machine()
    print(
        f"decoder training step, r50_nusc dims, {args.layers} layers, 20 points, "
        f"{'explicit' if args.explicit else 'fused'} attention, {args.threads} threads"
    )
    head = " ".join(f"{m + ' MB':>14s}" for m in MODES) + " ".join(f"{m + ' s':>12s}" for m in MODES)
    print(f"{'N':>5s} {head} {'mem van/dec':>12s} {'time van/dec':>13s}")
    table = {}
    for n in args.queries:
        res = {m: measure(m, n, args.layers, args.threads, args.explicit, args.repeats) for m in MODES}
        table[n] = res
        mem = " ".join(f"{res[m][0]:14.1f}" for m in MODES)
        tim = " ".join(f"{res[m][1]:12.3f}" for m in MODES)
        r_mem = res["vanilla"][0] / max(res["decoupled"][0], 1e-6)
        r_time = res["vanilla"][1] / max(res["decoupled"][1], 1e-9)
        print(f"{n:5d} {mem}{tim} {r_mem:12.2f} {r_time:13.2f}", flush=True)
    if args.png:
        plot(table, args.png, f"{args.layers} layers, {'explicit' if args.explicit else 'fused'} attention")


def plot(table, path, subtitle):
    """Memory and time against the number of instance queries, one line per mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = sorted(table)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for i, (ax, label) in enumerate(zip(axes, ("peak memory growth (MB)", "time per step (s)"))):
        for mode in MODES:
            ax.plot(ns, [table[n][mode][i] for n in ns], marker="o", label=mode)
        ax.set_xlabel("instance queries N (x 20 points)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"decoder training step by self-attention mode ({subtitle})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
