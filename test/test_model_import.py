"""Official checkpoint import and the model file: exact official names/shapes, errors that name keys,
config versions and their in-memory upgrade."""

import dataclasses
import os
import re
from pathlib import Path

import pytest
import torch

from maptr_ros.model import (
    DEFAULT_MODEL_FILE,
    ModelConfig,
    ModelFileError,
    build_model,
    get_config,
    load_model_file,
    save_model_file,
)
from maptr_ros.model.config import CONFIG_VERSION, upgrade_config_dict
from maptr_ros.model.import_official import (
    detect_config,
    import_checkpoint,
    is_dropped,
    official_to_ours,
    ours_to_official,
)
from maptr_ros.tools.import_checkpoint import main

REF = Path(__file__).resolve().parent / "data"  # the official checkpoints' key names and shapes
KEY_FILES = {
    "r50_nusc": "official_r50_state_dict_keys.txt",
    "r50_nusc_centerline": "official_r50_centerline_state_dict_keys.txt",
}


def _official_state(name, seed=0):
    """A state dict with exactly the official names and shapes, random values."""
    path = REF / KEY_FILES[name]
    g = torch.Generator().manual_seed(seed)
    state = {}
    for line in path.read_text().splitlines():
        key, shape = line.split(" ", 1)
        dims = tuple(int(x) for x in re.findall(r"\d+", shape))
        state[key] = torch.randn(dims, generator=g) if dims else torch.tensor(7)
    return state


@pytest.fixture(scope="module")
def r50_state():
    return _official_state("r50_nusc")


def test_every_official_key_is_mapped_or_dropped(r50_state):
    own = set(build_model(get_config("r50_nusc")).state_dict())
    mapped = {}
    for key in r50_state:
        if is_dropped(key):
            assert official_to_ours(key) is None or official_to_ours(key) not in own, key
            continue
        ours = official_to_ours(key)
        assert ours in own, f"{key} -> {ours}"
        assert ours_to_official(ours) == key  # the name errors about missing keys give
        mapped[ours] = key
    assert set(mapped) == own  # one-to-one, nothing of ours left out


@pytest.mark.parametrize("name", list(KEY_FILES))
def test_import_round_trip(tmp_path, name):
    state = _official_state(name, seed=1)
    assert detect_config(state).name == name
    src = tmp_path / "official.pth"
    torch.save({"meta": {"epoch": 24}, "state_dict": state}, src)
    out = tmp_path / "ours.pt"
    assert main([str(src), str(out)]) == 0
    model, cfg, meta = load_model_file(out)
    assert cfg.name == name and meta["source_file"] == "official.pth"
    sd = model.state_dict()
    for official, ours in [
        (
            "pts_bbox_head.transformer.decoder.layers.3.attentions.1.attn.in_proj_weight",
            "decoder.layers.3.attn_pts.attn.in_proj_weight",
        ),
        ("pts_bbox_head.transformer.decoder.layers.5.norms.2.weight", "decoder.layers.5.norm_cross.weight"),
        (
            "pts_bbox_head.transformer.encoder.depth_net.depth_conv.3.global_avg_pool.1.weight",
            "lss.depth_net.depth_conv.3.global_avg_pool.1.weight",
        ),
        ("pts_bbox_head.transformer.reference_points.weight", "reference_points.weight"),
        ("img_backbone.layer4.2.bn3.running_var", "img_backbone.layer4.2.bn3.running_var"),
    ]:
        assert torch.equal(sd[ours], state[official]), ours


def _expect_error(state, tmp_path, pattern):
    src = tmp_path / "bad.pth"
    torch.save({"state_dict": state}, src)
    with pytest.raises(ModelFileError, match=pattern):
        import_checkpoint(src, tmp_path / "out.pt", config="r50_nusc")
    assert not (tmp_path / "out.pt").exists()


def test_missing_key_is_named(r50_state, tmp_path):
    state = dict(r50_state)
    del state["pts_bbox_head.reg_branches.2.4.bias"]
    _expect_error(
        state,
        tmp_path,
        r"missing: pts_bbox_head\.reg_branches\.2\.4\.bias \(ours: reg_branches\.2\.4\.bias\)",
    )


def test_missing_attention_key_names_the_official_key(r50_state, tmp_path):
    state = dict(r50_state)
    del state["pts_bbox_head.transformer.decoder.layers.3.attentions.2.sampling_offsets.weight"]
    del state["pts_bbox_head.transformer.decoder.layers.1.attentions.0.attn.in_proj_weight"]
    _expect_error(
        state,
        tmp_path,
        r"2 missing: pts_bbox_head\.transformer\.decoder\.layers\.1\.attentions\.0\.attn\.in_proj_weight "
        r"\(ours: decoder\.layers\.1\.attn_inst\.attn\.in_proj_weight\), "
        r"pts_bbox_head\.transformer\.decoder\.layers\.3\.attentions\.2\.sampling_offsets\.weight",
    )


def test_extra_key_is_named(r50_state, tmp_path):
    state = dict(r50_state)
    state["pts_bbox_head.transformer.decoder.layers.0.attentions.3.foo"] = torch.zeros(2)
    _expect_error(
        state, tmp_path, r"unexpected: pts_bbox_head\.transformer\.decoder\.layers\.0\.attentions\.3\.foo"
    )


def test_misshaped_key_is_named(r50_state, tmp_path):
    state = dict(r50_state)
    state["pts_bbox_head.pts_embedding.weight"] = torch.zeros(30, 512)
    _expect_error(
        state, tmp_path, r"mis-shaped: pts_bbox_head\.pts_embedding\.weight: checkpoint \(30, 512\)"
    )


def test_cli_reports_error(tmp_path, capsys):
    assert main([str(tmp_path / "nope.pth"), str(tmp_path / "o.pt")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("maptr-import-checkpoint: ") and "nope.pth" in err and err.count("\n") == 1


@pytest.mark.parametrize("content", [os.urandom(4096), b"", b"PK\x03\x04 not really a zip"])
def test_cli_garbage_file_one_line_no_pickle_hint(tmp_path, capsys, content):
    src = tmp_path / "garbage.pth"
    src.write_bytes(content)
    assert main([str(src), str(tmp_path / "o.pt")]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"maptr-import-checkpoint: {src}: not a readable PyTorch checkpoint")
    assert err.count("\n") == 1 and "trust-pickle" not in err and "Traceback" not in err
    assert not (tmp_path / "o.pt").exists()


def test_cli_not_a_maptrv2_checkpoint(tmp_path, capsys):
    src = tmp_path / "other.pth"
    torch.save({"state_dict": {"conv.weight": torch.zeros(2)}}, src)
    assert main([str(src), str(tmp_path / "o.pt")]) == 1
    err = capsys.readouterr().err
    assert f"{src}: no 'pts_bbox_head.cls_branches.0.6.weight'" in err and err.count("\n") == 1


def test_model_file_round_trip_and_errors(tmp_path):
    cfg = get_config("tiny")
    model = build_model(cfg)
    path = save_model_file(tmp_path / "m.pt", model, meta={"epoch": 3})
    loaded, cfg2, meta = load_model_file(path)
    assert cfg2 == cfg and meta == {"epoch": 3} and not loaded.training
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k

    blob = torch.load(path, weights_only=True)
    blob["state_dict"]["cls_branches.0.6.weight"] = torch.zeros(4, cfg.embed_dims)
    del blob["state_dict"]["pts_embedding.weight"]
    torch.save(blob, tmp_path / "bad_tensors.pt")
    with pytest.raises(
        ModelFileError,
        match=r"bad_tensors\.pt.*missing \(pts_embedding\.weight\).*"
        r"mis-shaped \(cls_branches\.0\.6\.weight",
    ):
        load_model_file(tmp_path / "bad_tensors.pt")

    blob = torch.load(path, weights_only=True)
    blob["config"]["num_heads"] = 5
    torch.save(blob, tmp_path / "bad_cfg.pt")
    with pytest.raises(ModelFileError, match=r"bad_cfg\.pt.*embed_dims 64 not divisible by num_heads 5"):
        load_model_file(tmp_path / "bad_cfg.pt")

    blob = torch.load(path, weights_only=True)
    blob["config"]["new_field"] = 1
    torch.save(blob, tmp_path / "future.pt")
    with pytest.raises(ModelFileError, match=r"future\.pt.*unknown: \['new_field'\]"):
        load_model_file(tmp_path / "future.pt")

    torch.save({"state_dict": {}}, tmp_path / "official_like.pth")
    with pytest.raises(ModelFileError, match="maptr-import-checkpoint"):
        load_model_file(tmp_path / "official_like.pth")
    with pytest.raises(FileNotFoundError, match="absent.pt"):
        load_model_file(tmp_path / "absent.pt")


class _MmcvLikeMeta:
    """Stands for the arbitrary objects (mmcv Config, ...) an official checkpoint's meta holds."""

    def __init__(self):
        self.config = "model = dict(type='MapTRv2')"


def test_pickled_metadata_needs_trust(r50_state, tmp_path):
    src = tmp_path / "official_meta.pth"
    torch.save({"meta": _MmcvLikeMeta(), "state_dict": r50_state}, src)
    with pytest.raises(ModelFileError, match=r"Python object .*_MmcvLikeMeta.*pass --trust-pickle"):
        import_checkpoint(src, tmp_path / "o.pt")
    out = import_checkpoint(src, tmp_path / "o.pt", trust_pickle=True)
    assert load_model_file(out)[1].name == "r50_nusc"


# ---------------------------------------------------------------------------------- config versions
def _version1_file(path, cfg, **blob_changes):
    """A model file exactly as maptr_ros wrote them before config versions were stored (format
    version 1: no ``config_version`` key)."""
    model = build_model(cfg)
    blob = {
        "format": "maptr_ros.model",
        "version": 1,
        "config": cfg.to_dict(),
        "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
        "meta": {"epoch": 1},
    }
    blob.update(blob_changes)
    torch.save(blob, str(path))
    return model


def test_version1_model_file_loads(tmp_path):
    cfg = get_config("tiny", num_layers=1)
    model = _version1_file(tmp_path / "v1.pt", cfg)
    loaded, cfg2, meta = load_model_file(tmp_path / "v1.pt")
    assert cfg2 == cfg and meta == {"epoch": 1}
    assert all(torch.equal(v, loaded.state_dict()[k]) for k, v in model.state_dict().items())
    # a file written now records the config version
    blob = torch.load(save_model_file(tmp_path / "now.pt", loaded), weights_only=True)
    assert blob["config_version"] == CONFIG_VERSION and blob["version"] == 1


def test_shipped_weights_load():
    model, cfg, meta = load_model_file(DEFAULT_MODEL_FILE)
    assert cfg.name == "tiny" and not model.training
    # the training record travels in the file: fine-tuned on the randomised world with fixed scenes mixed in
    data = meta["train_config"]["data"]
    assert data["world"] == "randomised" and data["mix_fixed_scenes"] > 0 and meta["iterations"] > 0


def _step_adds_field(d):
    """A version 1 -> 2 step as a future maptr_ros would write it: a new field, filled with the value
    that keeps the old behaviour, and a renamed one."""
    d = dict(d)
    d["future_knob"] = 0
    d["max_detections"] = d.pop("max_num")
    return d


def test_upgrade_steps_fill_new_keys_in_order():
    old = get_config("tiny").to_dict()
    up = upgrade_config_dict(old, 1, "f.pt", steps=[_step_adds_field])
    assert up["future_knob"] == 0 and up["max_detections"] == old["max_num"] and "max_num" not in up
    assert "max_num" in old  # the input is untouched
    assert upgrade_config_dict(up, 2, "f.pt", steps=[_step_adds_field]) == up  # already current
    twice = upgrade_config_dict(old, 1, "f.pt", steps=[_step_adds_field, lambda d: {**d, "b": 1}])
    assert twice["b"] == 1 and twice["future_knob"] == 0
    with pytest.raises(ValueError, match=r"f\.pt: model config version 3 is newer .*up to 2"):
        upgrade_config_dict(old, 3, "f.pt", steps=[_step_adds_field])
    with pytest.raises(ValueError, match=r"f\.pt: model config version 0 is not a positive integer"):
        upgrade_config_dict(old, 0, "f.pt")


def test_newer_or_unknown_config_refused_naming_the_file(tmp_path):
    cfg = get_config("tiny", num_layers=1)
    _version1_file(tmp_path / "newer.pt", cfg, config_version=CONFIG_VERSION + 1)
    with pytest.raises(ModelFileError, match=r"newer\.pt.*newer than this maptr_ros reads"):
        load_model_file(tmp_path / "newer.pt")
    d = cfg.to_dict()
    d["no_such_field"] = 3
    _version1_file(tmp_path / "unknown.pt", cfg, config=d)
    with pytest.raises(ModelFileError, match=r"unknown\.pt.*unknown: \['no_such_field'\]"):
        load_model_file(tmp_path / "unknown.pt")
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    assert "no_such_field" not in names
