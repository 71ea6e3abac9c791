"""Official Argoverse 2 3-D checkpoints: names and shapes, detection, import, refusals.

The key lists ``test/data/official_av2_3d_r50*_state_dict_keys.txt`` are derived from the
official configs ``maptrv2_av2_3d_r50_6ep.py`` / ``..._w_centerline.py`` and the module code
(hustvl/MapTR, branch maptrv2, commit e03f097: ``projects/configs/maptrv2/`` and
``projects/mmdet3d_plugin/maptr/``), not read from a downloaded checkpoint: they are the nuScenes
R50 lists with what the AV2 config changes: ``transformer.cams_embeds`` (7, 256) (``num_cams=7``),
``transformer.reference_points`` (3, 256) / (3,) and every ``reg_branches.{l}.4`` (3, 256) / (3,)
(``code_size=3``, ``z_cfg pred_z_flag``), the (unused) ``positional_encoding`` tables
``row_embed`` (bev_h = 100, 128) and ``col_embed`` (bev_w = 200, 128); the w_centerline list
also has 4 classes and (70 + 300, 512) instance queries. Everything else (backbone, FPN, LSS
depth net with the 22-value camera MLP, the stride-2 downsample, decoder, seg heads) is shaped
as for nuScenes.
"""

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from maptr_ros.model import ModelFileError, build_model, get_config, load_model_file
from maptr_ros.model.import_official import detect_config, import_checkpoint, is_dropped, official_to_ours

REF = Path(__file__).resolve().parent / "data"
KEY_FILES = {
    "r50_av2_3d": "official_av2_3d_r50_state_dict_keys.txt",
    "r50_av2_3d_centerline": "official_av2_3d_r50_centerline_state_dict_keys.txt",
}


def _official_state(name, seed=0):
    g = torch.Generator().manual_seed(seed)
    state = {}
    for line in (REF / KEY_FILES[name]).read_text().splitlines():
        key, shape = line.split(" ", 1)
        dims = tuple(int(x) for x in re.findall(r"\d+", shape))
        state[key] = torch.randn(dims, generator=g) if dims else torch.tensor(7)
    return state


@pytest.mark.parametrize("name", list(KEY_FILES))
def test_every_official_av2_key_is_mapped_or_dropped_one_to_one(name):
    state = _official_state(name)
    own = build_model(get_config(name)).state_dict()
    mapped = {}
    for key, value in state.items():
        if is_dropped(key):
            continue
        ours = official_to_ours(key)
        assert ours in own, f"{key} -> {ours}"
        assert tuple(own[ours].shape) == tuple(value.shape), key
        mapped[ours] = key
    assert set(mapped) == set(own)
    assert state["pts_bbox_head.transformer.cams_embeds"].shape == (7, 256)


@pytest.mark.parametrize("name", list(KEY_FILES))
def test_av2_import_round_trip(tmp_path, name):
    state = _official_state(name, seed=3)
    assert detect_config(state).name == name
    src = tmp_path / "maptrv2_av2_3d_r50_6ep.pth"
    torch.save({"meta": {"epoch": 6}, "state_dict": state}, src)
    model, cfg, meta = load_model_file(import_checkpoint(src, tmp_path / "av2.pt"))
    assert cfg.name == name and cfg.code_size == 3 and cfg.num_cams == 7
    # the official AV2 models work in the ego frame: the node must not put them at lidar_top
    from maptr_ros.ros.assembly import model_lidar_pose
    from maptr_ros.ros.node_params import NodeParams

    assert np.array_equal(model_lidar_pose(NodeParams(), meta), np.eye(4))
    sd = model.state_dict()
    for official, ours in [
        ("pts_bbox_head.reg_branches.5.4.weight", "reg_branches.5.4.weight"),
        ("pts_bbox_head.transformer.reference_points.bias", "reference_points.bias"),
        (
            "pts_bbox_head.transformer.decoder.layers.2.attentions.2.value_proj.weight",
            "decoder.layers.2.cross_attn.value_proj.weight",
        ),
    ]:
        assert torch.equal(sd[ours], state[official]), ours


def test_av2_checkpoint_into_a_nuscenes_config_names_the_shapes(tmp_path):
    src = tmp_path / "av2.pth"
    torch.save({"state_dict": _official_state("r50_av2_3d")}, src)
    with pytest.raises(
        ModelFileError, match=r"mis-shaped: .*reference_points\.weight: checkpoint \(3, 256\)"
    ):
        import_checkpoint(src, tmp_path / "out.pt", config="r50_nusc")


def _state_from(key_file):
    lines = (REF / key_file).read_text().splitlines()
    return {
        k: torch.zeros(tuple(int(x) for x in re.findall(r"\d+", s)))
        for k, s in (l.split(" ", 1) for l in lines)
    }


@pytest.mark.parametrize(
    "name, key_file, pattern",
    [
        ("r50_av2_3d_hybrid", KEY_FILES["r50_av2_3d"], r"missing: .*pv_attn"),
        ("r50_nusc_bevfree", "official_r50_state_dict_keys.txt", r"unexpected: .*encoder\.depth_net"),
    ],
)
def test_no_official_checkpoint_for_pv_kinds(tmp_path, name, key_file, pattern):
    """The released code has BEV cross-attention only: an official file cannot fill PV weights
    (hybrid), and a BEV-free model has no place for the LSS weights."""
    src = tmp_path / "official.pth"
    torch.save({"state_dict": _state_from(key_file)}, src)
    with pytest.raises(ModelFileError, match=pattern):
        import_checkpoint(src, tmp_path / "out.pt", config=name)
