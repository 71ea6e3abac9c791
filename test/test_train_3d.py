"""3-D map elements (code size 3) through GT orders, matcher, losses and the official 3-D Chamfer AP."""

import numpy as np
import pytest
import torch
from scipy.spatial import distance
from shapely.geometry import LineString

from maptr_ros.eval.chamfer_ap import evaluate, resample_lines
from maptr_ros.model.decode import normalize_points
from maptr_ros.train.losses import LossConfig, set_loss
from maptr_ros.train.matcher import hungarian_match
from maptr_ros.train.permutations import PAD_VALUE, build_gt_orders, element_orders

PC3 = (-30.0, -15.0, -5.0, 30.0, 15.0, 3.0)


def test_orders_carry_z_interpolated_along_the_planar_arc_length():
    line = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 2.0], [10.0, 10.0, 2.0]])
    o = element_orders(line, 0, num_pts=5, code=3)
    assert o.shape == (2, 5, 3)
    # planar length 20: points at 0, 5, 10, 15, 20 m along x then y; z rises on the first leg only
    assert np.allclose(o[0], [[0, 0, 0], [5, 0, 1], [10, 0, 2], [10, 5, 2], [10, 10, 2]])
    assert np.allclose(o[1], o[0][::-1])
    # shapely interpolates the same 3-D points (GEOS lengths are planar)
    ls = LineString(line)
    ref = [ls.interpolate(d).coords[0] for d in np.linspace(0, ls.length, 5)]
    assert np.allclose(o[0], ref)
    with pytest.raises(ValueError, match=r"needs \(n, 3\) points"):
        element_orders(line[:, :2], 0, code=3)


def test_build_gt_orders_3d_clamps_xy_only_and_pads():
    ring = np.array([[0, 0, 1.0], [4, 0, 1.0], [4, 40, 1.5], [0, 0, 1.0]])  # y beyond +15
    labels, orders, counts = build_gt_orders([{"cls": 1, "pts": ring}], PC3, num_pts=20, code=3)
    assert orders.shape == (1, 19, 20, 3) and counts.tolist() == [3]
    valid = orders[0, :3]
    assert valid[..., 1].max() == 15.0 and valid[..., 2].max() == pytest.approx(1.5)
    assert (orders[0, 3:] == PAD_VALUE).all()


def _pred_for(orders_m, order=0, noise=0.0, seed=0):
    g = np.random.default_rng(seed)
    return normalize_points(
        torch.tensor(orders_m[:, order] + noise * g.standard_normal(orders_m[:, 0].shape)), PC3
    )


def test_matcher_and_point_loss_use_the_height():
    a = np.array([[-5.0, 0, 0.0], [5.0, 0, 0.0]])
    b = np.array([[-5.0, 0, 2.0], [5.0, 0, 2.0]])  # same xy, 2 m higher
    labels, orders, _ = build_gt_orders([{"cls": 0, "pts": a}, {"cls": 0, "pts": b}], PC3, num_pts=20, code=3)
    orders_n = normalize_points(torch.from_numpy(orders), PC3)
    pred = orders_n[[1, 0], 0].float()  # query 0 = b, query 1 = a
    cls = torch.full((2, 3), -5.0)
    cls[:, 0] = 5.0
    q, g, o = hungarian_match(cls, pred, torch.from_numpy(labels), orders_n)
    assert dict(zip(q.tolist(), g.tolist())) == {0: 1, 1: 0}  # only z tells them apart
    targets = [{"labels": torch.from_numpy(labels), "orders": torch.from_numpy(orders)}]
    cfg = LossConfig()
    exact = set_loss(cls[None, None], pred[None, None, None].squeeze(2), targets, PC3, cfg)
    assert exact["loss_pts"].item() == pytest.approx(0.0, abs=1e-5)
    lifted = pred.clone()
    lifted[..., 2] += 0.5 / 8.0  # 0.5 m higher
    off = set_loss(cls[None, None], lifted[None, None], targets, PC3, cfg)
    # 5 x sum |dz_n| over 2 elements x 20 points / 2 positives = 5 * 20 * 0.0625
    assert off["loss_pts"].item() == pytest.approx(5 * 20 * 0.0625, rel=1e-4)


def _ref_cd(a, b):
    d = distance.cdist(a, b, "euclidean")
    return (d.min(1).mean() + d.min(0).mean()) / 2


def test_3d_chamfer_ap_scores_height_errors():
    gt = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    preds = {
        "s": [(0, 0.9, gt + [0.0, 0.0, 1.2])],  # right in x, y, 1.2 m too high
    }
    gts = {"s": [(0, gt)]}
    r3 = evaluate(gts, preds, ["divider"], code_size=3)
    r2 = evaluate(gts, preds, ["divider"], code_size=2)
    assert r2["AP"]["divider"] == {0.5: 1.0, 1.0: 1.0, 1.5: 1.0}  # the planar metric cannot see z
    assert r3["AP"]["divider"] == {0.5: 0.0, 1.0: 0.0, 1.5: 1.0}
    res = resample_lines([gt + [0, 0, 1.2]], 100, code=3)[0]
    assert _ref_cd(res, resample_lines([gt], 100, code=3)[0]) == pytest.approx(1.2)
    with pytest.raises(ValueError, match=r"needs >= 2 points of \(x, y, z\)"):
        evaluate({"s": [(0, gt[:, :2])]}, preds, ["divider"], code_size=3)


def test_3d_chamfer_ap_matches_a_per_pair_reference_on_random_scenes():
    """The vectorised 3-D metric against the official algorithm written out per pair."""
    g = np.random.default_rng(5)
    gts, preds = {}, {}
    for s in range(6):
        gl = []
        for _ in range(g.integers(1, 5)):
            n = g.integers(2, 6)
            gl.append((int(g.integers(0, 2)), np.cumsum(g.normal(0, 3, (n, 3)), 0) + g.normal(0, 5, 3)))
        gts[f"s{s}"] = gl
        pl = []
        for c, line in gl:
            for _ in range(2):
                pl.append((c, float(g.random()), line + g.normal(0, 0.6, line.shape)))
        preds[f"s{s}"] = pl
    got = evaluate(gts, preds, ["a", "b"], code_size=3)
    thr = (0.5, 1.0, 1.5)
    for ci, name in enumerate(["a", "b"]):
        for t in thr:
            tps, scores, num_gt = [], [], 0
            for tok in gts:
                gl = [resample_lines([p], 100, code=3)[0] for c, p in gts[tok] if c == ci]
                pl = [(sc, resample_lines([p], 100, code=3)[0]) for c, sc, p in preds[tok] if c == ci]
                num_gt += len(gl)
                order = np.argsort(-np.array([sc for sc, _ in pl])) if pl else []
                taken = [False] * len(gl)
                for k in order:
                    sc, p = pl[k]
                    cds = []
                    for gg in gl:
                        buf_p = LineString(p[:, :2]).buffer(2.0, cap_style=2, join_style=2)
                        buf_g = LineString(gg[:, :2]).buffer(2.0, cap_style=2, join_style=2)
                        cds.append(_ref_cd(p, gg) if buf_p.intersects(buf_g) else 100.0)
                    ok = False
                    if cds:
                        j = int(np.argmin(cds))
                        ok = cds[j] <= t and not taken[j]
                        taken[j] = taken[j] or ok
                    tps.append(1.0 if ok else 0.0)
                    scores.append(sc)
            order = np.argsort(-np.array(scores))
            tp = np.cumsum(np.array(tps)[order])
            fp = np.cumsum(1 - np.array(tps)[order])
            rec, prec = tp / max(num_gt, 1e-9), tp / np.maximum(tp + fp, 1e-9)
            mrec = np.concatenate([[0], rec, [1]])
            mpre = np.concatenate([[0], prec, [0]])
            mpre = np.maximum.accumulate(mpre[::-1])[::-1]
            i = np.where(mrec[1:] != mrec[:-1])[0]
            ap = np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1])
            assert got["AP"][name][t] == pytest.approx(ap, abs=1e-5), (name, t)


def test_maptr_eval_code_size_3_reads_and_scores_heights(tmp_path, capsys):
    import json

    from maptr_ros.eval.formats import write_results_json
    from maptr_ros.tools import eval as cli

    gt = [[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]]
    gt_file = tmp_path / "gt.json"
    gt_file.write_text(
        json.dumps(
            {"GTs": [{"sample_token": "s", "vectors": [{"pts": gt, "type": 0, "cls_name": "divider"}]}]}
        )
    )
    pred_file = tmp_path / "pred.json"
    write_results_json(str(pred_file), {"s": [(0, 0.9, np.array(gt) + [0, 0, 1.2])]}, ["divider"])
    assert len(json.loads(pred_file.read_text())["results"][0]["vectors"][0]["pts"][0]) == 3  # z kept
    out = tmp_path / "m.json"
    assert (
        cli.main(["--gt", str(gt_file), "--pred", str(pred_file), "--code-size", "3", "--out", str(out)]) == 0
    )
    assert json.loads(out.read_text())["AP"]["divider"] == {"0.5": 0.0, "1.0": 0.0, "1.5": 1.0}
    assert cli.main(["--gt", str(gt_file), "--pred", str(pred_file), "--out", str(out)]) == 0  # planar
    assert json.loads(out.read_text())["AP"]["divider"] == {"0.5": 1.0, "1.0": 1.0, "1.5": 1.0}
    gt_file.write_text(
        json.dumps({"GTs": [{"sample_token": "s", "vectors": [{"pts": [[0, 0], [1, 0]], "type": 0}]}]})
    )
    capsys.readouterr()
    assert cli.main(["--gt", str(gt_file), "--pred", str(pred_file), "--code-size", "3"]) == 1
    assert "must be a list of [x, y, z] points" in capsys.readouterr().err
