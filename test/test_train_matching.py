"""Permutation-equivalent GT, hierarchical matching and the set losses on hand-made tensors."""

import math

import numpy as np
import pytest
import torch

from maptr_ros.train.losses import (
    LossConfig,
    depth_bin_targets,
    depth_loss,
    layer_set_loss,
    normalize_pts,
    set_loss,
)
from maptr_ros.train.matcher import hungarian_match, match_costs_numpy
from maptr_ros.train.permutations import PAD_VALUE, build_gt_orders, element_orders, resample_polyline

PC = (-15.0, -30.0, -10.0, 15.0, 30.0, 10.0)


def test_resample_equal_arc_length():
    pts = np.array([[0.0, 0.0], [0.0, 3.0], [4.0, 3.0]])  # length 7
    r = resample_polyline(pts, 8)
    np.testing.assert_allclose(r[0], [0, 0])
    np.testing.assert_allclose(r[3], [0, 3])
    np.testing.assert_allclose(r[7], [4, 3])
    np.testing.assert_allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 1.0, atol=1e-12)


def test_orders_per_kind():
    line = np.array([[0.0, 0.0], [0.0, 5.0], [2.0, 9.0]])
    o = element_orders(line, 0, num_pts=5)
    assert o.shape == (2, 5, 2)
    np.testing.assert_allclose(o[1], o[0][::-1])
    square = np.array([[0, 0], [0, 2], [2, 2], [2, 0], [0, 0]], float)
    o = element_orders(square, 1, num_pts=9)
    assert o.shape == (4, 9, 2)
    starts = {tuple(x) for x in o[:, 0]}
    assert starts == {(0, 0), (0, 2), (2, 2), (2, 0)}  # start points are the original vertices
    assert all(np.allclose(x[0], x[-1]) for x in o)  # rings stay closed
    assert element_orders(line, 3, num_pts=5).shape == (1, 5, 2)  # centerline: one order
    assert element_orders(square, 1, num_pts=9, mode="fixed").shape == (1, 9, 2)
    ring = np.stack([np.cos(np.linspace(0, 2 * np.pi, 31)), np.sin(np.linspace(0, 2 * np.pi, 31))], 1)
    ring[-1] = ring[0]
    o = element_orders(ring, 2, num_pts=20, rng=np.random.default_rng(0))
    assert o.shape == (19, 20, 2) and len({tuple(np.round(x[0], 9)) for x in o}) == 19


def test_build_gt_orders_pad_and_clamp():
    vecs = [
        {"cls": 0, "pts": np.array([[0.0, -40.0], [0.0, 0.0]])},
        {"cls": 3, "pts": np.array([[1.0, 1.0], [2.0, 2.0]])},
    ]
    labels, orders, n = build_gt_orders(vecs, PC, num_pts=20, class_ids=(0, 1, 2))
    assert labels.tolist() == [0] and n.tolist() == [2] and orders.shape == (1, 19, 20, 2)
    assert orders[0, :2, :, 1].min() == -30.0  # clamped to the range
    assert np.all(orders[0, 2:] == PAD_VALUE)
    labels, orders, n = build_gt_orders([], PC)
    assert orders.shape == (0, 19, 20, 2)


def _norm(x):
    return normalize_pts(torch.as_tensor(x, dtype=torch.float32), PC)


def _gt(vecs, num_pts=20, **kw):
    labels, orders, _ = build_gt_orders(vecs, PC, num_pts=num_pts, **kw)
    return torch.as_tensor(labels), torch.as_tensor(orders)


def test_reversed_polyline_and_rotated_polygon_match_with_zero_point_cost():
    line = np.array([[-3.0, -10.0], [-2.0, 0.0], [-4.0, 12.0]])
    square = np.array([[5, 5], [5, 9], [9, 9], [9, 5], [5, 5]], float)
    labels, orders = _gt([{"cls": 0, "pts": line}, {"cls": 1, "pts": square}])
    rotated = np.concatenate([np.roll(square[:-1], 2, axis=0), np.roll(square[:-1], 2, axis=0)[:1]])
    preds = np.stack([resample_polyline(rotated, 20), resample_polyline(line[::-1], 20)])
    cls = torch.zeros(2, 3)
    _, pts_cost, order = match_costs_numpy(cls, _norm(preds), labels, _norm(orders))
    assert pts_cost[0, 1] == pytest.approx(0.0, abs=1e-4)
    assert pts_cost[1, 0] == pytest.approx(0.0, abs=1e-4)
    assert order[1, 0] == 1 and order[0, 1] == 2
    q, g, o = hungarian_match(cls, _norm(preds), labels, _norm(orders))
    assert dict(zip(q.tolist(), g.tolist())) == {0: 1, 1: 0}


def test_centerline_does_not_match_its_reverse():
    cl = np.array([[0.0, -20.0], [0.0, 20.0]])
    labels, orders = _gt([{"cls": 3, "pts": cl}], class_ids=(0, 1, 2, 3))
    rev = resample_polyline(cl[::-1], 20)[None]
    _, pts_cost, _ = match_costs_numpy(torch.zeros(1, 4), _norm(rev), labels, _norm(orders))
    assert pts_cost[0, 0] > 1.0
    labels, orders = _gt([{"cls": 0, "pts": cl}])  # the same geometry as a divider does match
    _, pts_cost, _ = match_costs_numpy(torch.zeros(1, 3), _norm(rev), labels, _norm(orders))
    assert pts_cost[0, 0] == pytest.approx(0.0, abs=1e-4)


def test_cost_is_vectorised_and_hungarian_optimal():
    rng = np.random.default_rng(1)
    cls = torch.as_tensor(rng.normal(size=(7, 3)), dtype=torch.float32)
    pts = torch.as_tensor(rng.uniform(size=(7, 20, 2)), dtype=torch.float32)
    vecs = [{"cls": int(rng.integers(3)), "pts": rng.uniform(-10, 10, size=(4, 2))} for _ in range(4)]
    labels, orders = _gt(vecs)
    cost, _, _ = match_costs_numpy(cls, pts, labels, _norm(orders))
    q, g, _ = hungarian_match(cls, pts, labels, _norm(orders))
    best = min(
        sum(cost[p[i], i] for i in range(4)) for p in __import__("itertools").permutations(range(7), 4)
    )
    assert cost[q.numpy(), g.numpy()].sum() == pytest.approx(best, rel=1e-5)
    # explicit loop reference for one entry of the focal class cost
    p = torch.sigmoid(cls[2, labels[1]])
    ref = 2.0 * (-(p + 1e-12).log() * 0.25 * (1 - p) ** 2 + (1 - p + 1e-12).log() * 0.75 * p**2)
    pts_ref = 5.0 * min((pts[2] - _norm(orders[1, o])).abs().sum() for o in range(2))
    assert cost[2, 1] == pytest.approx(float(ref + pts_ref), rel=1e-5)


def test_loss_values_hand_worked():
    """GT divider (0,0)->(0,6) with 3 points; query 0 near its reverse, query 1 far away."""
    labels, orders = _gt([{"cls": 0, "pts": np.array([[0.0, 0.0], [0.0, 6.0]])}], num_pts=3, max_orders=2)
    pts = torch.tensor(
        [[[0.6, 0.6], [0.65, 0.55], [0.6, 0.5]], [[0.1, 0.1], [0.1, 0.1], [0.1, 0.1]]], requires_grad=True
    )
    cls = torch.zeros(2, 3, requires_grad=True)
    losses = layer_set_loss(cls[None], pts[None], [{"labels": labels, "orders": orders}], PC, LossConfig())
    # focal at p = 0.5: positive 0.25 * 0.25 * ln2, negative 0.75 * 0.25 * ln2; 1 + 5 entries; x2 / 1
    assert losses["cls"].item() == pytest.approx(2.0 * (0.0625 + 5 * 0.1875) * math.log(2), rel=1e-5)
    # L1 to the reversed order: 0.1 + (0.15 + 0) + 0.1 = 0.35, x5
    assert losses["pts"].item() == pytest.approx(5.0 * 0.35, rel=1e-5)
    # metres: pred (3,6),(4.5,3),(3,0); GT edges (0,-3) twice; cos = 3 / sqrt(1.5^2 + 9)
    assert losses["dir"].item() == pytest.approx(0.005 * 2 * (1 - 3 / math.sqrt(11.25)), rel=1e-5)
    sum(losses.values()).backward()
    assert pts.grad[0].abs().sum() > 0 and pts.grad[1].abs().sum() == 0


def test_empty_gt_sample_is_all_background():
    pts = torch.rand(2, 1, 5, 20, 2, requires_grad=True)
    cls = torch.zeros(2, 1, 5, 3, requires_grad=True)
    empty = {"labels": torch.zeros(0, dtype=torch.long), "orders": torch.zeros(0, 19, 20, 2)}
    out = set_loss(cls, pts, [empty], PC, LossConfig())
    assert set(out) == {"loss_cls", "loss_pts", "loss_dir", "d0.loss_cls", "d0.loss_pts", "d0.loss_dir"}
    assert out["loss_cls"].item() == pytest.approx(2.0 * 15 * 0.1875 * math.log(2), rel=1e-5)
    assert out["loss_pts"].item() == 0.0
    sum(out.values()).backward()
    assert cls.grad.abs().sum() > 0 and torch.isfinite(pts.grad).all()


def test_depth_bins_and_loss():
    d = torch.tensor([0.0, 0.7, 1.0, 1.49, 1.5, 34.9, 35.0, 40.0])
    bins, valid = depth_bin_targets(d, (1.0, 35.0, 0.5), 68)
    assert valid.tolist() == [False, False, True, True, True, True, False, False]
    assert bins[valid].tolist() == [0, 0, 1, 67]
    logits = torch.zeros(1, 1, 68, 1, 2)
    logits[0, 0, 5, 0, 0] = 10.0
    md = torch.tensor([[[[3.6, 0.0]]]])  # bin floor((3.6-0.5)/0.5) - 1 = 5; second cell empty
    expect = -torch.log_softmax(logits[0, 0, :, 0, 0], 0)[5]
    assert depth_loss(logits, md, (1.0, 35.0, 0.5)).item() == pytest.approx(expect.item(), rel=1e-3)
