"""Equivalence of an engine's outputs with the PyTorch model's: raw outputs and the decoded top-k.

``compare_outputs(ref, test, cfg)`` takes two (cls (1,V,C) logits, pts (1,V,P,code) normalised)
pairs and reports, over the reference's top-k (k = ``cfg.max_num``, the decode's) detections:
the largest score difference, the largest point difference in metres (the same query compared,
whatever its rank), and whether the ranking agrees: test's top-k must hold the same
(query, label) pairs in the same order, except where neighbouring reference scores lie within
``tie`` of each other (swaps of near-ties are not errors), and the largest point difference of
the confident detections (reference score >= ``confident``, the node's default threshold): the
elements a user sees. ``Tolerance`` holds the limits; the values each precision is held to are
:data:`TOLERANCES` (:func:`tolerance_for`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from maptr_ros.model.decode import denormalize_points
from maptr_ros.vocabulary import DEFAULT_SCORE_THRESHOLD


@dataclass(frozen=True)
class Tolerance:
    score: float  # sigmoid score, absolute
    points_m: float  # metres, absolute, every point of each top-k detection
    tie: float  # reference scores closer than this may swap rank
    confident_m: float = math.inf  # metres, every point of the confident detections


TOLERANCES = {
    "fp32": Tolerance(score=1e-3, points_m=0.05, tie=1e-3),
    "bf16": Tolerance(score=0.03, points_m=3.0, tie=0.03),
    "bf16mixed": Tolerance(score=0.03, points_m=3.0, tie=0.03, confident_m=0.25),
    "int8": Tolerance(score=0.08, points_m=8.0, tie=0.08, confident_m=1.0),
}
"""fp32 engines vs fp32 torch: the ranking the same, scores within 1e-3, points within 5 cm. Not
bit-equal: the exported frustum geometry rounds differently in float32, and the truncating BEV
cell index sends a few rays of 150,000 into a neighbouring cell (on the official parity fixture,
ONNX Runtime: 5 rays, scores 7e-4, points 3 cm; OpenVINO: 3 rays, within the fixture checker's
1e-4 / 2e-3 m). bf16 engines vs fp32 torch: what torch ``bf16all`` itself meets on the demo frame
with margin (its own differences there: scores 0.019, points 2.7 m on low-score detections).
``bf16mixed`` (the decoder's point arithmetic in float32) meets the bf16 limits and keeps the
confident detections within 0.25 m (shipped ``tiny`` weights, two demo frames: 0.07 m; ``bf16all``
there: 0.36 m). ``int8``: the quantised network's scores move by up to a few hundredths and its
low-score points by metres (shipped ``tiny``, demo frame: 0.023, 4.2 m); held to 0.08 / 8 m and
the confident detections to 1 m. What counts for int8 is the mAP (``bench/route_accuracy.py``)."""


def tolerance_for(precision: str) -> Tolerance:
    """The :data:`TOLERANCES` entry a route of ``precision`` is held to (``bf16`` / ``bf16all`` /
    ``fp16``: ``bf16``)."""
    if precision in TOLERANCES:
        return TOLERANCES[precision]
    return TOLERANCES["bf16"]


@dataclass
class Comparison:
    k: int
    max_score_diff: float
    max_point_diff_m: float
    rank_ok: bool
    first_rank_error: int  # -1 = none
    max_logit_diff: float
    max_norm_point_diff: float
    confident: int = 0  # reference top-k detections with score >= the confident threshold
    max_confident_point_diff_m: float = 0.0

    def within(self, tol: Tolerance) -> bool:
        return (
            self.rank_ok
            and self.max_score_diff <= tol.score
            and self.max_point_diff_m <= tol.points_m
            and self.max_confident_point_diff_m <= tol.confident_m
        )

    def summary(self) -> str:
        rank = "same" if self.rank_ok else f"differs from rank {self.first_rank_error}"
        return (
            f"top-{self.k}: ranking {rank}, max score diff {self.max_score_diff:.2e}, "
            f"max point diff {self.max_point_diff_m:.2e} m, {self.max_confident_point_diff_m:.2e} m on the "
            f"{self.confident} confident (raw: logits {self.max_logit_diff:.2e}, "
            f"normalised points {self.max_norm_point_diff:.2e})"
        )

    def as_dict(self) -> dict:
        return asdict(self)


def _topk(cls, k):
    scores = cls[0].float().sigmoid().flatten()
    s, idx = scores.topk(k)
    return scores, s, idx


def compare_outputs(
    ref, test, cfg, tie: float = 1e-4, k: int | None = None, confident: float = DEFAULT_SCORE_THRESHOLD
) -> Comparison:
    """ref, test: (cls (1,V,C), pts (1,V,P,code)) -> :class:`Comparison` (see the module doc)."""
    (rc, rp), (tc, tp) = ((torch.as_tensor(a).float(), torch.as_tensor(b).float()) for a, b in (ref, test))
    c = rc.shape[-1]
    k = min(k or cfg.max_num, rc[0].numel())
    r_all, r_s, r_idx = _topk(rc, k)
    t_all, _, t_idx = _topk(tc, k)
    score_diff = (t_all[r_idx] - r_s).abs().max().item()
    q = r_idx // c
    metres = (denormalize_points(tp[0, q], cfg.pc_range) - denormalize_points(rp[0, q], cfg.pc_range)).abs()
    sure = r_s >= confident
    first = -1
    for i in range(k):
        if t_idx[i] == r_idx[i]:
            continue
        # a swap is allowed when the test's pair at rank i has a reference score tied with rank i's
        if abs(r_all[t_idx[i]].item() - r_s[i].item()) > tie:
            first = i
            break
    return Comparison(
        k=k,
        max_score_diff=score_diff,
        max_point_diff_m=metres.max().item(),
        rank_ok=first < 0,
        first_rank_error=first,
        max_logit_diff=(tc - rc).abs().max().item(),
        max_norm_point_diff=(tp - rp).abs().max().item(),
        confident=int(sure.sum()),
        max_confident_point_diff_m=metres[sure].max().item() if sure.any() else 0.0,
    )


def demo_batch(cfg, seed: int = 0, image_scale: float = 0.5) -> dict:
    """A real input: the first frame of the synthetic world's validation split (the demo's world),
    preprocessed for ``cfg`` -> the model batch (torch tensors)."""
    from maptr_ros.data.synthetic import SyntheticDataset
    from maptr_ros.model import preprocess

    sample = SyntheticDataset("val", num_scenes=1, frames_per_scene=1, seed=seed, image_scale=image_scale)[0]
    calib = {k: sample[k] for k in ("intrinsics", "cam2ego", "lidar2ego")}
    images = sample["images"][: cfg.num_cams]
    if len(images) != cfg.num_cams:
        raise ValueError(f"the demo rig has {len(images)} cameras, the model {cfg.num_cams}")
    return preprocess([images], [calib], cfg)


def check_engine(engine, model, cfg, batch, precision: str = "fp32") -> tuple[Comparison, bool]:
    """Run ``engine`` and the fp32 PyTorch ``model`` on ``batch`` -> (comparison, within the
    tolerance of ``precision``: :func:`tolerance_for`)."""
    import copy

    from .torch_engine import TorchEngine

    ref = TorchEngine(copy.deepcopy(model), torch.device("cpu"), "fp32")(batch)
    tol = tolerance_for(precision)
    comp = compare_outputs(ref, engine(batch), cfg, tie=tol.tie)
    return comp, comp.within(tol)
