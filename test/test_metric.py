"""Official Chamfer AP: hand-worked example, the official code's edge cases, ties, JSON files, CLI,
and agreement with a direct per-sample transcription of the official algorithm (hustvl/MapTR,
branch maptrv2, commit e03f097: ``projects/mmdet3d_plugin/datasets/map_utils/``)."""

import json

import numpy as np
import pytest
from scipy.spatial import distance
from shapely.geometry import LineString

from maptr_ros.eval import chamfer_ap, formats
from maptr_ros.eval.chamfer_ap import evaluate, resample_lines
from maptr_ros.tools import eval as cli

ONE = ("divider",)


def _line(*pts):
    return np.array(pts, dtype=np.float64)


# ------------------------------------------------------------------------------------------
# a direct transcription of the official algorithm (full matrices, shapely everywhere), the reference


def _ref_resample(pts, num=100):
    line = LineString(pts)
    return np.array([line.interpolate(d).coords[0] for d in np.linspace(0, line.length, num)])


def _ref_evaluate(gts, preds, class_names, thresholds=(0.5, 1.0, 1.5)):
    tokens = list(gts)
    cls_aps = np.zeros((len(thresholds), len(class_names)))
    for ci in range(len(class_names)):
        gens, gtl = [], []
        for t in tokens:
            p = [
                (s, pts if len(pts) == 100 else _ref_resample(pts))
                for c, s, pts in preds[t]
                if c == ci and len(pts) >= 2
            ]
            gens.append(p)
            gtl.append([_ref_resample(pts) for c, pts in gts[t] if c == ci])
        num_gts = sum(len(g) for g in gtl)
        for ti, thr in enumerate(thresholds):
            tps, fps, scores = [], [], []
            for p, g in zip(gens, gtl):
                tp, fp = np.zeros(len(p), np.float32), np.zeros(len(p), np.float32)
                s = np.array([x[0] for x in p], dtype=np.float64)
                if len(g) == 0:
                    fp[...] = 1
                elif len(p):
                    M = np.full((len(p), len(g)), -100.0)
                    for a, (_, pl) in enumerate(p):
                        ba = LineString(pl).buffer(2.0, cap_style=2, join_style=2)
                        for b, gl in enumerate(g):
                            bg = LineString(gl).buffer(2.0, cap_style=2, join_style=2)
                            if ba.intersects(bg):
                                d = distance.cdist(pl, gl, "euclidean")
                                M[a, b] = -(d.min(-1).mean() + d.min(-2).mean()) / 2
                    mmax, marg = M.max(1), M.argmax(1)
                    covered = np.zeros(len(g), bool)
                    for i in np.argsort(-s):
                        if mmax[i] >= -thr and not covered[marg[i]]:
                            covered[marg[i]] = True
                            tp[i] = 1
                        else:
                            fp[i] = 1
                tps.append(tp), fps.append(fp), scores.append(s)
            scores = np.concatenate(scores)
            order = np.argsort(-scores)
            tp = np.cumsum(np.concatenate(tps)[order])
            fp = np.cumsum(np.concatenate(fps)[order])
            eps = np.finfo(np.float32).eps
            rec = tp / np.maximum(num_gts, eps)
            prec = tp / np.maximum(tp + fp, eps)
            mrec = np.hstack(([0], rec, [1])).astype(rec.dtype)
            mpre = np.hstack(([0], prec, [0])).astype(prec.dtype)
            for i in range(len(mpre) - 1, 0, -1):
                mpre[i - 1] = max(mpre[i - 1], mpre[i])
            ind = np.where(mrec[1:] != mrec[:-1])[0]
            cls_aps[ti, ci] = np.float32(np.sum((mrec[ind + 1] - mrec[ind]) * mpre[ind + 1]))
    return cls_aps


def _as_matrix(res, class_names):
    return np.array([[res["AP"][n][t] for n in class_names] for t in res["AP"][class_names[0]]])


# ------------------------------------------------------------------------------------------


def test_resample_matches_shapely_interpolate_exactly():
    rng = np.random.default_rng(1)
    lines = [rng.normal(size=(n, 2)) * 7 for n in (2, 3, 5, 20, 37)]
    lines.append(_line([0, 0], [0, 0], [1, 1], [1, 1], [3, 0]))  # repeated vertices
    lines.append(_line([2, 2], [2, 2]))  # zero length
    out = resample_lines(lines)
    for pts, r in zip(lines, out):
        np.testing.assert_array_equal(r, _ref_resample(pts))


def test_chamfer_distance_hand_value():
    a = resample_lines([_line([0, 0], [1, 0])])
    b = resample_lines([_line([1.1, 0], [2.1, 0])])
    assert chamfer_ap.chamfer_distance(a, b)[0] == pytest.approx(0.6)


def test_hand_worked_example():
    gts = {"A": [(0, _line([0, 0], [0, 10])), (0, _line([5, 0], [5, 10]))], "B": []}
    preds = {
        "A": [
            (0, 0.9, _line([0.4, 0], [0.4, 10])),  # CD 0.4 to g0: TP everywhere
            (0, 0.8, _line([0.2, 0], [0.2, 10])),  # nearest g0 already taken: FP, no fall-back
            (0, 0.7, _line([5.8, 0], [5.8, 10])),
        ],  # CD 0.8 to g1: FP @0.5, TP @1.0 / 1.5
        "B": [(0, 0.85, _line([0, 0], [0, 10]))],  # a sample without GT: FP
    }
    res = evaluate(gts, preds, ("divider", "ped_crossing"))
    # thr 0.5: TP FP FP FP, recall 0.5 at precision 1 -> 0.5;  thr 1.0: TP FP FP TP -> 0.5 + 0.5 * 0.5
    assert res["AP"]["divider"] == pytest.approx({0.5: 0.5, 1.0: 0.75, 1.5: 0.75})
    assert res["AP_class"]["divider"] == pytest.approx(2.0 / 3.0)
    assert res["AP_class"]["ped_crossing"] == 0.0  # no GT, no predictions
    assert res["mAP"] == pytest.approx(1.0 / 3.0)  # the mean covers every class
    assert res["num_gts"] == {"divider": 2, "ped_crossing": 0}
    assert res["num_dets"] == {"divider": 4, "ped_crossing": 0}


def test_flat_cap_buffer_is_binding():
    # CD 0.6 but the 2 m flat-cap buffers do not touch -> never a TP (as in the official code)
    gts = {"s": [(0, _line([1.1, 0], [2.1, 0]))]}
    preds = {"s": [(0, 0.9, _line([0, 0], [1, 0]))]}
    res = evaluate(gts, preds, ONE)
    assert res["AP"]["divider"] == {0.5: 0.0, 1.0: 0.0, 1.5: 0.0}
    # overlapping by 0.1 m the buffers touch: CD ~0.455 (0.504 and 0.405 directed), a TP everywhere
    preds = {"s": [(0, 0.9, _line([0, 0.0], [1.2, 0.0]))]}
    res = evaluate(gts, preds, ONE)
    assert res["AP"]["divider"] == pytest.approx({0.5: 1.0, 1.0: 1.0, 1.5: 1.0})


def test_zero_length_prediction_never_tp():
    gts = {"s": [(0, _line([0, 0], [0, 0.5]))]}
    preds = {"s": [(0, 0.9, _line([0, 0.2], [0, 0.2]))]}  # CD ~0.15 but an empty buffer
    assert evaluate(gts, preds, ONE)["AP_class"]["divider"] == 0.0
    # a zero-length GT counts in the recall but can never be matched either
    gts = {"s": [(0, _line([0, 0], [0, 5])), (0, _line([3, 3], [3, 3]))]}
    preds = {"s": [(0, 0.9, _line([0, 0], [0, 5])), (0, 0.8, _line([3, 3], [3, 3.01]))]}
    res = evaluate(gts, preds, ONE)
    assert res["num_gts"]["divider"] == 2
    assert res["AP"]["divider"] == pytest.approx({0.5: 0.5, 1.0: 0.5, 1.5: 0.5})


def test_prediction_of_100_points_not_resampled_and_short_ones_skipped():
    gt = _line([0, 0], [0, 10])
    clustered = np.zeros((100, 2))
    clustered[-1] = [0, 10]  # on the GT but 99 points at one end: CD 1.25 unless resampled
    gts = {"s": [(0, gt)]}
    res = evaluate(gts, {"s": [(0, 0.9, clustered)]}, ONE)
    assert res["AP"]["divider"] == pytest.approx({0.5: 0.0, 1.0: 0.0, 1.5: 1.0})
    res = evaluate(gts, {"s": [(0, 0.9, clustered[[0, -1]])]}, ONE)  # 2 points -> resampled
    assert res["AP"]["divider"] == pytest.approx({0.5: 1.0, 1.0: 1.0, 1.5: 1.0})
    # a one-point prediction is no detection at all (the AP does not drop)
    res = evaluate(gts, {"s": [(0, 0.99, _line([5, 5])), (0, 0.9, gt)]}, ONE)
    assert res["AP_class"]["divider"] == pytest.approx(1.0) and res["num_dets"]["divider"] == 1


def test_empty_inputs():
    assert evaluate({}, {}, ONE)["mAP"] == 0.0
    res = evaluate({"a": [], "b": []}, {"a": [], "b": []}, ONE)
    assert res["mAP"] == 0.0 and res["num_gts"]["divider"] == 0
    res = evaluate({"a": [(0, _line([0, 0], [1, 0]))]}, {"a": []}, ONE)
    assert res["mAP"] == 0.0 and res["num_gts"]["divider"] == 1
    with pytest.raises(ValueError, match="do not pair"):
        evaluate({"a": []}, {"b": []}, ONE)
    with pytest.raises(ValueError, match="needs >= 2 points"):
        evaluate({"a": [(0, _line([0, 0]))]}, {"a": []}, ONE)


def test_score_ties_follow_numpy_argsort_and_duplicate_gt_takes_first():
    # two identical GTs, 20 identical predictions with tied scores: numpy's argsort order picks
    # which predictions are TPs; the others compete for the first duplicate and lose
    g = _line([0, 0], [0, 10])
    gts = {"s": [(0, g), (0, g.copy())]}
    preds = {"s": [(0, 0.5, g + [0.1 * (k % 3), 0]) for k in range(20)]}
    res = evaluate(gts, preds, ONE)
    np.testing.assert_allclose(_as_matrix(res, ONE), _ref_evaluate(gts, preds, ONE), atol=0)


def test_matches_reference_on_random_scenes():
    rng = np.random.default_rng(7)
    names = ("divider", "ped_crossing", "boundary")
    gts, preds = {}, {}
    for i in range(25):
        g = []
        for _ in range(int(rng.integers(0, 6))):
            n = int(rng.integers(2, 8))
            g.append((int(rng.integers(0, 3)), np.cumsum(rng.normal(0, 2, size=(n, 2)), 0)))
        p = []
        for _ in range(int(rng.integers(0, 25))):
            c = int(rng.integers(0, 3))
            own = [pts for cc, pts in g if cc == c]
            if own and rng.random() < 0.7:
                src = resample_lines([own[int(rng.integers(len(own)))]], 20)[0]
                pts = src + rng.normal(0, rng.choice([0.1, 0.5, 1.2]), size=(20, 2))
            elif rng.random() < 0.1:
                pts = np.repeat(rng.normal(size=(1, 2)), 20, 0)  # zero length
            elif rng.random() < 0.1:
                pts = rng.normal(size=(100, 2))  # already 100 points
            else:
                pts = np.cumsum(rng.normal(0, 2, size=(20, 2)), 0)
            p.append((c, float(np.round(rng.random(), 1)), pts.astype(np.float32).astype(np.float64)))
        gts[f"t{i}"], preds[f"t{i}"] = g, p
    res = evaluate(gts, preds, names)
    ref = _ref_evaluate(gts, preds, names)
    np.testing.assert_allclose(_as_matrix(res, names), ref, atol=0)
    assert ref.max() > 0.2  # the scene is not trivially all-zero
    assert res["mAP"] == pytest.approx(ref.mean(0).mean())


# ------------------------------------------------------------------------------------------
# files and CLI


def _write_pair(tmp_path, extra_pred_token=None):
    gts = {
        "a": [(0, _line([0, 0], [0, 10])), (1, _line([2, 2], [4, 2], [4, 4], [2, 4], [2, 2]))],
        "b": [(2, _line([-5, -20], [-5, 20]))],
    }
    preds = {
        "a": [(0, 0.9, _line([0.3, 0], [0.3, 10])), (1, 0.8, _line([2, 2.2], [4, 2.2], [4, 4], [2, 4]))],
        "b": [(2, 0.7, _line([-5.5, -20], [-5.5, 20]))],
    }
    if extra_pred_token:
        preds[extra_pred_token] = []
    names = ("divider", "ped_crossing", "boundary")
    gt_path, pred_path = tmp_path / "gt.json", tmp_path / "pred.json"
    formats.write_gt_json(str(gt_path), gts.items(), names)
    formats.write_results_json(str(pred_path), preds, names)
    return gts, preds, names, gt_path, pred_path


def test_json_round_trip(tmp_path):
    gts, preds, names, gt_path, pred_path = _write_pair(tmp_path)
    doc = json.loads(gt_path.read_text())
    v = doc["GTs"][0]["vectors"][1]
    assert v["cls_name"] == "ped_crossing" and v["type"] == 1 and v["pts_num"] == 5
    rg, seen = formats.read_gt_json(str(gt_path))
    rp, meta = formats.read_results_json(str(pred_path))
    assert list(rg) == ["a", "b"] and seen == {0: "divider", 1: "ped_crossing", 2: "boundary"}
    np.testing.assert_array_equal(rg["a"][1][1], gts["a"][1][1])
    assert rp["b"][0][:2] == (2, 0.7) and "use_camera" in meta
    # samples as DESIGN.md "vectors" dicts work too
    doc = formats.gt_json([("x", [{"cls": 2, "pts": np.zeros((2, 2))}])], names)
    assert doc["GTs"][0]["vectors"][0]["cls_name"] == "boundary"


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        ('{"results": []}', "list under 'GTs'"),
        ('{"GTs": [{"vectors": []}]}', "no 'sample_token'"),
        ('{"GTs": [{"sample_token": "a", "vectors": [{"pts": [[0, 0]], "type": 0}]}]}', "at least 2"),
        ('{"GTs": [{"sample_token": "a", "vectors": [{"pts": [[0, 0], [1, 1]]}]}]}', "integer 'type'"),
        ('{"GTs": [{"sample_token": "a"}, {"sample_token": "a"}]}', "appears twice"),
    ],
)
def test_bad_gt_file_names_file(tmp_path, content, message):
    path = tmp_path / "bad_gt.json"
    path.write_text(content)
    with pytest.raises(ValueError, match=message) as err:
        formats.read_gt_json(str(path))
    assert "bad_gt.json" in str(err.value)


def test_bad_results_file(tmp_path):
    path = tmp_path / "bad_pred.json"
    path.write_text('{"results": [{"sample_token": "a", "vectors": [{"pts": [[0, 0], [1, 1]], "type": 0}]}]}')
    with pytest.raises(ValueError, match="bad_pred.json.*confidence_level"):
        formats.read_results_json(str(path))
    with pytest.raises(ValueError, match="file not found"):
        formats.read_results_json(str(tmp_path / "missing.json"))


def test_cli_table_and_json(tmp_path, capsys):
    gts, preds, names, gt_path, pred_path = _write_pair(tmp_path)
    out = tmp_path / "metrics.json"
    assert cli.main(["--gt", str(gt_path), "--pred", str(pred_path), "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "AP@0.5" in table and "ped_crossing" in table and "mAP" in table
    metrics = json.loads(out.read_text())
    expected = evaluate(gts, preds, names)
    assert metrics["mAP"] == pytest.approx(expected["mAP"])
    assert metrics["AP"]["divider"]["0.5"] == pytest.approx(1.0)
    assert metrics["official"]["NuscMap_chamfer/mAP"] == pytest.approx(expected["mAP"])
    assert "NuscMap_chamfer/boundary_AP_thr_1.5" in metrics["official"]


def test_cli_lists_unmatched_tokens(tmp_path, capsys):
    _, _, _, gt_path, pred_path = _write_pair(tmp_path, extra_pred_token="stray-token")
    assert cli.main(["--gt", str(gt_path), "--pred", str(pred_path)]) == 1
    err = capsys.readouterr().err
    assert "stray-token" in err and "pred.json" in err and err.count("\n") == 1


def test_cli_bad_file(tmp_path, capsys):
    bad = tmp_path / "broken.json"
    bad.write_text("[]")
    _, _, _, gt_path, _ = _write_pair(tmp_path)
    assert cli.main(["--gt", str(gt_path), "--pred", str(bad)]) == 1
    assert "broken.json" in capsys.readouterr().err


@pytest.mark.parametrize("which", ["gt", "pred"])
@pytest.mark.parametrize("content", [b"\x00\xff\xfe garbage \x9c", b"", None])
def test_cli_missing_or_garbage_file_one_line(tmp_path, capsys, which, content):
    _, _, _, gt_path, pred_path = _write_pair(tmp_path)
    bad = tmp_path / f"bad_{which}.json"
    if content is not None:
        bad.write_bytes(content)
    args = {"gt": gt_path, "pred": pred_path, which: bad}
    assert cli.main(["--gt", str(args["gt"]), "--pred", str(args["pred"])]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"maptr-eval: {bad}: ") and err.count("\n") == 1 and "Traceback" not in err


def _results_with(tmp_path, **vector):
    doc = {
        "results": [
            {"sample_token": "a", "vectors": [{"pts": [[0, 0], [1, 1]], "type": 0, "confidence_level": 0.5}]},
            {"sample_token": "b", "vectors": [{"pts": [[0, 0], [1, 1]], "type": 0, "confidence_level": 0.5}]},
        ]
    }
    doc["results"][1]["vectors"].append(
        {"pts": [[0, 0], [2, 2]], "type": 1, "confidence_level": 0.5, **vector}
    )
    path = tmp_path / "scores.json"
    path.write_text(json.dumps(doc))  # json writes NaN / Infinity literals, as Python's json reads them
    return path


@pytest.mark.parametrize("score", [float("nan"), float("inf"), float("-inf"), -0.01, 1.5])
def test_bad_confidence_is_refused_naming_the_entry(tmp_path, score):
    path = _results_with(tmp_path, confidence_level=score)
    with pytest.raises(ValueError, match=r"scores\.json: result vector 1 of sample 'b' has confidence_level"):
        formats.read_results_json(str(path))


def test_confidence_bounds_are_allowed(tmp_path):
    for score in (0.0, 1.0):
        preds, _ = formats.read_results_json(str(_results_with(tmp_path, confidence_level=score)))
        assert preds["b"][1][1] == score


def test_unknown_class_id_is_refused_naming_the_entry(tmp_path, capsys):
    path = _results_with(tmp_path, type=-1)
    with pytest.raises(
        ValueError, match=r"scores\.json: result vector 1 of sample 'b' has the negative class id -1"
    ):
        formats.read_results_json(str(path))
    _, _, _, gt_path, _ = _write_pair(tmp_path)
    path = _results_with(tmp_path, type=7)  # the GT names 3 classes
    assert cli.main(["--gt", str(gt_path), "--pred", str(path)]) == 1
    err = capsys.readouterr().err
    assert "scores.json: result vector 1 of sample 'b' has class id 7, unknown to the 3 classes" in err
    path = _results_with(tmp_path, type=1)
    assert cli.main(["--gt", str(gt_path), "--pred", str(path), "--classes", "divider"]) == 1
    assert "has class id 1, unknown to the 1 classes ['divider']" in capsys.readouterr().err


def test_matches_reference_on_map_like_scenes_near_thresholds():
    # long smooth lines and offset copies whose distances straddle 0.5 / 1.0 / 1.5 m and the
    # 4 m buffer reach: exercises every pruning bound of the fast path
    rng = np.random.default_rng(11)
    names = ("divider", "ped_crossing", "boundary")
    gts, preds = {}, {}
    for i in range(8):
        g = []
        for _ in range(6):
            s = np.linspace(0, rng.uniform(5, 50), int(rng.integers(2, 12)))[:, None]
            ang = rng.uniform(0, np.pi) + rng.normal(0, 0.02) * s
            pts = rng.uniform(-10, 10, 2) + np.cumsum(
                np.concatenate([np.zeros((1, 1)), np.diff(s, axis=0)])
                * np.concatenate([np.cos(ang), np.sin(ang)], 1),
                0,
            )
            g.append((int(rng.integers(0, 3)), pts))
        p = []
        for c, pts in g:
            for off in rng.uniform(0, 2.2, size=3):
                shift = off * np.array([np.cos(rng.uniform(0, 2 * np.pi)), np.sin(rng.uniform(0, 2 * np.pi))])
                line = resample_lines([pts], 20)[0] + shift + rng.normal(0, 0.05, (20, 2))
                p.append((c if rng.random() < 0.9 else int(rng.integers(0, 3)), float(rng.random()), line))
        gts[f"m{i}"], preds[f"m{i}"] = g, p
    res = evaluate(gts, preds, names)
    ref = _ref_evaluate(gts, preds, names)
    np.testing.assert_allclose(_as_matrix(res, names), ref, atol=0)
    assert 0.05 < ref[0].mean() < ref[2].mean() < 0.999  # thresholds matter here
