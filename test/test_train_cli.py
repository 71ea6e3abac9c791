"""maptr-train and maptr-eval-model end to end on tiny settings, and the ablation switches."""

import json
import os

import numpy as np
import pytest
import torch

from maptr_ros.model import load_model_file
from maptr_ros.tools import eval_model
from maptr_ros.tools import train as cli
from maptr_ros.train.losses import LossConfig, total_loss
from maptr_ros.train.targets import set_targets

SMALL_SET = [
    "--set",
    "input_size=(128, 72)",
    "--set",
    "img_scale=0.08",
    "--set",
    "num_vec_one2one=8",
    "--set",
    "num_vec_one2many=16",
    "--set",
    "k_one2many=2",
    "--set",
    "max_num=8",
    "--set",
    "num_layers=1",
    "--set",
    "embed_dims=32",
    "--set",
    "ffn_dims=64",
    "--set",
    "num_heads=2",
]


def test_ablation_switches_reach_the_configs(capsys):
    a = cli.build_parser().parse_args(
        [
            "--perm",
            "fixed",
            "--self-attn",
            "inter",
            "--k-one2many",
            "4",
            "--num-one2many",
            "32",
            "--no-depth-loss",
            "--no-pv-seg",
        ]
    )
    tc = cli.config_from_args(a)
    cfg = tc.model_config()
    assert (cfg.self_attn_mode, cfg.k_one2many, cfg.num_vec_one2many, cfg.pv_seg, cfg.bev_seg) == (
        "inter",
        4,
        32,
        False,
        True,
    )
    assert tc.perm_mode == "fixed" and not tc.loss.depth and not tc.loss.pv_seg and tc.loss.bev_seg
    assert (
        cli.config_from_args(cli.build_parser().parse_args(["--no-one2many"])).model_config().one2many
        is False
    )
    assert cli.main(["--set", "self_attn_mode=diagonal"]) == 1
    capsys.readouterr()
    assert cli.main(["--set", "no_such_field=1"]) == 1
    assert (
        "--set no_such_field: no such model config field (fields: name, class_names,"
        in capsys.readouterr().err
    )
    assert cli.main(["--set", "num_layers"]) == 1


def test_fixed_order_and_one2many_targets():
    cfg = cli.config_from_args(cli.build_parser().parse_args([])).model_config()
    square = {"cls": 1, "pts": [[0, 0], [0, 4], [4, 4], [4, 0], [0, 0]]}
    line = {"cls": 0, "pts": [[-5, -5], [-5, 5]]}
    t = set_targets([square, line], cfg, "v2")
    assert (t["orders"][:, :, 0, 0] > -1000).sum(1).tolist() == [4, 2]
    assert t["labels_one2many"].tolist() == [1, 0] * cfg.k_one2many
    t = set_targets([square, line], cfg, "fixed")
    assert (t["orders"][:, :, 0, 0] > -1000).sum(1).tolist() == [1, 1]


def test_dense_loss_switches():
    out = {
        "cls": torch.zeros(1, 1, 4, 3),
        "pts": torch.rand(1, 1, 4, 20, 2),
        "depth_logits": torch.zeros(1, 2, 34, 3, 4),
        "bev_seg": torch.zeros(1, 1, 8, 4),
        "pv_seg": torch.zeros(1, 2, 1, 3, 4),
    }
    tg = {
        "per_sample": [{"labels": torch.zeros(0, dtype=torch.long), "orders": torch.zeros(0, 19, 20, 2)}],
        "min_depth": torch.full((1, 2, 3, 4), 5.0),
        "bev_mask": torch.ones(1, 1, 8, 4),
        "pv_mask": torch.zeros(1, 2, 1, 3, 4),
    }
    pc, db = (-15, -30, -10, 15, 30, 10), (1.0, 35.0, 1.0)
    _, parts = total_loss(out, tg, LossConfig(), pc, db)
    assert parts["loss_depth"].item() == pytest.approx(3.0 * torch.log(torch.tensor(34.0)).item(), rel=1e-5)
    assert parts["loss_bev_seg"].item() == pytest.approx(4.0 * torch.log(torch.tensor(2.0)).item(), rel=1e-5)
    assert parts["loss_pv_seg"].item() == pytest.approx(2.0 * torch.log(torch.tensor(2.0)).item(), rel=1e-5)
    _, parts = total_loss(
        out, tg, LossConfig(depth=False, bev_seg=False, pv_seg=False, aux_layers=False), pc, db
    )
    assert set(parts) == {"loss_cls", "loss_pts", "loss_dir"}


def test_train_cli_export_then_eval_model(tmp_path):
    torch.set_num_threads(1)
    data = [
        "--train-scenes",
        "1",
        "--train-frames-per-scene",
        "2",
        "--val-scenes",
        "1",
        "--val-frames-per-scene",
        "2",
        "--data-seed",
        "5",
        "--cache-root",
        str(tmp_path / "cache"),
    ]
    model_file = tmp_path / "m.pt"
    assert (
        cli.main(
            [
                "--out",
                str(tmp_path / "run"),
                *SMALL_SET,
                *data,
                "--max-iters",
                "2",
                "--batch-size",
                "1",
                "--eval-every",
                "1",
                "--eval-frames",
                "1",
                "--export",
                str(model_file),
                "--threads",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    model, cfg, meta = load_model_file(str(model_file))
    assert cfg.input_size == (128, 72) and meta["iterations"] == 2 and "val_mAP" in meta
    assert os.path.exists(tmp_path / "run" / "curves.png")
    out = tmp_path / "eval"
    assert (
        eval_model.main(
            [
                str(model_file),
                "--out",
                str(out),
                "--scenes",
                "1",
                "--frames-per-scene",
                "2",
                "--data-seed",
                "5",
                "--cache-root",
                str(tmp_path / "cache"),
                "--pictures",
                "1",
            ]
        )
        == 0
    )
    from maptr_ros.eval.formats import read_gt_json, read_results_json

    preds, results_meta = read_results_json(str(out / "results.json"))
    gts, _ = read_gt_json(str(out / "gt.json"))
    assert set(preds) == set(gts) and len(gts) == 2
    assert all(len(v) == cfg.max_num for v in preds.values())
    metrics = json.load(open(out / "metrics.json"))
    # no absolute machine path in the written files: outside the working directory, the file name
    assert metrics["model_file"] == results_meta["model_file"] == model_file.name
    assert metrics["num_frames"] == 2 and metrics["mAP"] == pytest.approx(meta["val_mAP"], abs=1e-9)
    assert list(out.glob("bev_*.png"))


def test_init_from_a_model_file_fine_tunes_and_refuses_a_misfit(tmp_path, capsys):
    torch.set_num_threads(1)
    data = [
        "--train-scenes",
        "1",
        "--train-frames-per-scene",
        "2",
        "--val-scenes",
        "1",
        "--val-frames-per-scene",
        "1",
        "--data-seed",
        "6",
        "--cache-root",
        str(tmp_path / "cache"),
    ]
    common = [
        *SMALL_SET,
        *data,
        "--batch-size",
        "1",
        "--eval-every",
        "0",
        "--no-final-eval",
        "--threads",
        "1",
        "--no-progress",
    ]
    first = tmp_path / "first.pt"
    assert cli.main(["--out", str(tmp_path / "a"), *common, "--max-iters", "1", "--export", str(first)]) == 0
    tuned = tmp_path / "tuned.pt"
    assert (
        cli.main(
            [
                "--out",
                str(tmp_path / "b"),
                *common,
                "--max-iters",
                "1",
                "--init",
                str(first),
                "--lr",
                "0",
                "--weight-decay",
                "0",
                "--export",
                str(tuned),
            ]
        )
        == 0
    )
    a, _, _ = load_model_file(str(first))
    b, _, meta = load_model_file(str(tuned))
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        if "running_" in name or "num_batches" in name:  # BatchNorm statistics still move
            continue
        assert torch.equal(x, y), name  # lr 0: the init weights, unchanged
    assert meta["iterations"] == 1
    capsys.readouterr()
    misfit = ["--out", str(tmp_path / "c"), *common, "--set", "num_layers=2", "--max-iters", "1"]
    assert cli.main([*misfit, "--init", str(first)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"maptr-train: {first}: weights do not fit the model") and err.count("\n") == 1
    assert cli.main(["--out", str(tmp_path / "d"), *common, "--init", str(tmp_path / "nope.pt")]) == 1
    assert "nope.pt: no such model file" in capsys.readouterr().err


def _one_line_error(capsys, prog: str, path) -> str:
    err = capsys.readouterr().err
    assert err.startswith(f"{prog}: ") and str(path) in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_train_cli_refuses_missing_or_garbage_files_in_one_line(tmp_path, capsys):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(2048))
    run = [
        "--out",
        str(tmp_path / "run"),
        *SMALL_SET,
        "--cache-root",
        str(tmp_path / "cache"),
        "--no-progress",
    ]
    assert cli.main([*run, "--resume", str(garbage)]) == 1
    assert "not a readable training checkpoint" in _one_line_error(capsys, "maptr-train", garbage)
    assert cli.main([*run, "--resume", str(tmp_path / "absent.pt")]) == 1
    _one_line_error(capsys, "maptr-train", tmp_path / "absent.pt")
    assert cli.main([*run, "--init", str(garbage)]) == 1
    assert "not a readable model file" in _one_line_error(capsys, "maptr-train", garbage)
    assert cli.main([*run, "--set", "num_heads=5"]) == 1
    assert "bad model configuration" in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()  # refused before any data was prepared


def test_train_cli_planted_resume_file_is_refused(tmp_path, capsys):
    marker = tmp_path / "pwned"

    class Planted:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    planted = tmp_path / "planted.pt"
    torch.save({"state": Planted()}, planted)
    run = [
        "--out",
        str(tmp_path / "run"),
        *SMALL_SET,
        "--cache-root",
        str(tmp_path / "cache"),
        "--no-progress",
    ]
    assert cli.main([*run, "--resume", str(planted)]) == 1
    assert "refusing a training checkpoint" in _one_line_error(capsys, "maptr-train", planted)
    assert not marker.exists()


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_eval_model_cli_refuses_missing_or_garbage_model_file(tmp_path, capsys):
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x80\x04 not a model" * 20)
    args = ["--out", str(tmp_path / "eval"), "--cache-root", str(tmp_path / "cache")]
    assert eval_model.main([str(garbage), *args]) == 1
    assert "not a readable model file" in _one_line_error(capsys, "maptr-eval-model", garbage)
    assert eval_model.main([str(tmp_path / "absent.pt"), *args]) == 1
    _one_line_error(capsys, "maptr-eval-model", tmp_path / "absent.pt")
    assert not (tmp_path / "eval").exists()


def test_world_flag_reaches_the_data_config_and_needs_the_synthetic_source(tmp_path, capsys):
    tc = cli.config_from_args(cli.build_parser().parse_args(["--world", "randomised"]))
    assert tc.data.world == "randomised"
    assert cli.config_from_args(cli.build_parser().parse_args([])).data.world == "fixed"
    args = ["--out", str(tmp_path / "run"), "--dataset", "nuscenes", "--world", "randomised"]
    assert cli.main(args) == 1
    assert "synthetic world" in capsys.readouterr().err
    assert eval_model.main(["default", "--out", str(tmp_path / "e"), "--split", "test"]) == 1
    assert "--split test" in capsys.readouterr().err
    assert not (tmp_path / "run").exists() and not (tmp_path / "e").exists()


def _eval_args(out, cache, *extra):
    return [
        "--out",
        str(out),
        "--scenes",
        "1",
        "--frames-per-scene",
        "2",
        "--data-seed",
        "3",
        "--cache-root",
        str(cache),
        "--pictures",
        "0",
        *extra,
    ]


def test_eval_model_on_the_style_holdout_split(tmp_path, model_file):
    out = tmp_path / "hold"
    assert (
        eval_model.main(
            [
                str(model_file),
                *_eval_args(out, tmp_path / "cache", "--world", "randomised", "--split", "holdout"),
            ]
        )
        == 0
    )
    metrics = json.load(open(out / "metrics.json"))
    assert metrics["num_frames"] == 2 and metrics["backend"] == "torch"
    assert metrics["data"]["world"] == "randomised" and metrics["data"]["split"] == "holdout"
    caches = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert caches and all(c.startswith("synthetic_randomised_holdout_s1x2_seed3_") for c in caches)


@pytest.mark.slow
def test_eval_model_backend_onnxruntime_scores_like_torch(tmp_path, model_file, monkeypatch):
    pytest.importorskip("onnxruntime")
    monkeypatch.setenv("MAPTR_ENGINE_CACHE", str(tmp_path / "engines"))
    from maptr_ros.eval.formats import read_results_json

    runs = {}
    for backend in ("torch", "onnxruntime"):
        out = tmp_path / backend
        assert (
            eval_model.main([str(model_file), *_eval_args(out, tmp_path / "cache", "--backend", backend)])
            == 0
        )
        runs[backend] = (
            json.load(open(out / "metrics.json")),
            read_results_json(str(out / "results.json"))[0],
        )
    (m_t, p_t), (m_o, p_o) = runs["torch"], runs["onnxruntime"]
    assert m_o["backend"] == "onnxruntime" and list((tmp_path / "engines").glob("*.onnx"))
    assert set(p_t) == set(p_o) and len(p_t) == 2
    for tok in p_t:
        a = sorted(p_t[tok], key=lambda e: -e[1])
        b = sorted(p_o[tok], key=lambda e: -e[1])
        assert len(a) == len(b)
        np.testing.assert_allclose([e[1] for e in a], [e[1] for e in b], atol=2e-3)
    assert m_o["mAP"] == pytest.approx(m_t["mAP"], abs=0.02)
