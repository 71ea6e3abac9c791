"""Official checkpoint import and the model file: exact official names/shapes, errors that name keys."""

import re
from pathlib import Path

import pytest
import torch

from maptr_ros.model import ModelFileError, build_model, get_config, load_model_file, save_model_file
from maptr_ros.model.import_official import (
    detect_config,
    import_checkpoint,
    is_dropped,
    main,
    official_to_ours,
)

REF = Path("/work/shared/reference")
KEY_FILES = {
    "r50_nusc": "official_r50_state_dict_keys.txt",
    "r50_nusc_centerline": "official_r50_centerline_state_dict_keys.txt",
}


def _official_state(name, seed=0):
    """A state dict with exactly the official names and shapes, random values."""
    path = REF / KEY_FILES[name]
    if not path.is_file():
        pytest.skip(f"{path} not available")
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
    _expect_error(state, tmp_path, r"missing: reg_branches\.2\.4\.bias")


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
    assert "nope.pth" in capsys.readouterr().err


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
    with pytest.raises(ModelFileError, match="--trust-pickle"):
        import_checkpoint(src, tmp_path / "o.pt")
    out = import_checkpoint(src, tmp_path / "o.pt", trust_pickle=True)
    assert load_model_file(out)[1].name == "r50_nusc"
