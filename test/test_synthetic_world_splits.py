"""The fixed and the randomised synthetic world, and the style-holdout split."""

import hashlib

import numpy as np
import pytest
from synthetic_golden import assert_close_to_golden, load_golden, render_split

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.data.synthetic import SPLITS, SyntheticDataset, make_scene
from maptr_ros.data.synthetic.dataset import family_of
from maptr_ros.data.synthetic.renderer import Renderer
from maptr_ros.data.synthetic.rig_variation import HOLDOUT_RIG, TRAIN_RESOLUTIONS, vary_rig
from maptr_ros.model.config import get_config
from maptr_ros.train.sources import DataConfig, cache_dir_for, open_split

SCALE = 0.16

# sha256 of _gt_digest(SyntheticDataset(split, 2, 2, seed=5, image_scale=0.16)): the ground truth
# (calibration, poses, vectors, tokens) is computed CPU-independently (``synthetic.exact``) and stays
# bit-identical on every CPU. It is the fixed world of before the randomised world existed (commit
# 1cacf04) up to float noise: "train" bit for bit, "val" within 6e-13 m.
FIXED_WORLD_GT_SHA256 = {
    "train": "2e6a1973b3e578096330161096a180d6c5d4800285f3280c3399598d179f6b09",
    "val": "5c8af99bde78ab9ae4eed7726c70710adc9107b809441dfcf20cc7859637811b",
}


def _gt_digest(ds) -> str:
    h = hashlib.sha256()
    for i in range(len(ds)):
        s = ds.ground_truth(i)
        for key in ("intrinsics", "cam2ego", "lidar2ego", "ego2global"):
            h.update(np.asarray(s[key], np.float64).tobytes())
        for v in s["vectors"]:
            h.update(int(v["cls"]).to_bytes(1, "little"))
            h.update(np.asarray(v["pts"], np.float64).tobytes())
        h.update(f"{s['token']} {s['timestamp']}".encode())
    return h.hexdigest()


@pytest.mark.parametrize("split", ["train", "val"])
def test_the_fixed_world_is_bit_identical_to_before(split):
    """Ground truth bit for bit; images and depth as the stored golden within the tolerances of
    ``synthetic_golden`` (other CPUs' SIMD kernels change their last bits)."""
    ds = SyntheticDataset(split, 2, 2, seed=5, image_scale=SCALE)
    assert _gt_digest(ds) == FIXED_WORLD_GT_SHA256[split]
    golden = load_golden()
    now = render_split(split)
    assert_close_to_golden(
        now["images"], now["depth"], golden[f"{split}_images"], golden[f"{split}_depth"], split
    )
    fixed = SyntheticDataset(split, 2, 2, seed=5, image_scale=SCALE, world="fixed")
    assert _gt_digest(fixed) == _gt_digest(ds)
    for i in range(len(ds)):
        assert all(np.array_equal(a, b) for a, b in zip(fixed[i]["images"], ds[i]["images"], strict=True))


def test_the_fixed_world_renders_through_the_one_nuscenes_rig_renderer():
    """The same frame from make_scene + Renderer by hand (the path the fixed world always took)."""
    ds = SyntheticDataset("val", 2, 3, seed=1, image_scale=SCALE)
    scene = make_scene(1, "val", 1, 3)
    i = 1 * 3 + 2
    ego2global = ds.ground_truth(i)["ego2global"]
    rng = np.random.default_rng(np.random.SeedSequence([1, SPLITS["val"], 1, 2, 7]))
    images, depth = Renderer(nuscenes_rig(), SCALE).render(scene.layout, ego2global, scene.vehicles, rng)
    s = ds[i]
    for a, b in zip(images, s["images"], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(depth, s["depth"])
    assert ds.scene(1).rig is None and ds.scene(1).sensor is None


def test_the_holdout_split_has_layouts_of_its_own():
    assert set(SPLITS) == {"train", "val", "holdout"} and len(set(SPLITS.values())) == 3
    assert family_of("holdout") == "holdout" and family_of("train") == family_of("val") == "train"
    hold = [make_scene(0, "holdout", i, 5).layout for i in range(6)]
    others = [make_scene(0, split, i, 5).layout for split in ("train", "val") for i in range(6)]
    for h in hold:
        assert h.name.startswith("syn-holdout-")
        for o in others:
            assert not np.allclose(h.center, o.center)
            assert h.drivable.symmetric_difference(o.drivable).area > 0.5 * h.drivable.area


def test_randomised_ground_truth_equals_the_fixed_worlds():
    """Appearance, rig and camera model never touch the GT: the same layouts, drives and vectors."""
    for split in ("train", "holdout"):
        fixed = SyntheticDataset(split, 3, 2, seed=2, image_scale=SCALE, with_depth=False)
        rand = SyntheticDataset(split, 3, 2, seed=2, image_scale=SCALE, with_depth=False, world="randomised")
        for i in range(len(fixed)):
            a, b = fixed.ground_truth(i), rand.ground_truth(i)
            assert a["token"] == b["token"] and a["timestamp"] == b["timestamp"]
            np.testing.assert_array_equal(a["ego2global"], b["ego2global"])
            np.testing.assert_array_equal(a["lidar2ego"], b["lidar2ego"])
            assert len(a["vectors"]) == len(b["vectors"]) > 0
            for u, v in zip(a["vectors"], b["vectors"]):
                assert u["cls"] == v["cls"]
                np.testing.assert_array_equal(u["pts"], v["pts"])


def test_randomised_scenes_have_their_own_rig_look_and_camera():
    ds = SyntheticDataset("train", 6, 1, seed=0, image_scale=SCALE, world="randomised")
    hold = vary_rig(nuscenes_rig(), np.random.default_rng(0), "holdout").scaled(SCALE)
    sizes, sensors = set(), set()
    for j in range(6):
        s = ds[j]
        scene = ds.scene(j)
        assert scene.layout.style["family"] == "train"
        assert not np.allclose(s["intrinsics"], hold.intrinsics)
        h, w = s["images"][0].shape[:2]
        assert (w, h) in {(round(a * SCALE), round(b * SCALE)) for a, b in TRAIN_RESOLUTIONS}
        assert s["depth"].shape[1:] == (h, w)
        np.testing.assert_array_equal(s["intrinsics"], ds.scene_rig(scene).intrinsics)
        sizes.add((w, h))
        sensors.add(scene.sensor)
        if not scene.layout.style["vehicles"]:
            assert scene.vehicles == []
        else:
            assert len(scene.vehicles) == len(make_scene(0, "train", j, 1).vehicles)
    assert len(sizes) >= 2 and len(sensors) == 6
    a = SyntheticDataset("train", 1, 1, seed=0, image_scale=SCALE, world="randomised")[0]
    b = SyntheticDataset("train", 1, 1, seed=0, image_scale=SCALE)[0]
    assert (
        a["images"][0].shape != b["images"][0].shape
        or np.abs(a["images"][0].astype(int) - b["images"][0].astype(int)).mean() > 5
    )
    again = SyntheticDataset("train", 1, 1, seed=0, image_scale=SCALE, world="randomised")[0]
    for x, y in zip(a["images"], again["images"]):
        np.testing.assert_array_equal(x, y)  # reproducible


def test_the_style_holdout_split_uses_the_holdout_look_and_rig_only():
    from maptr_ros.data.synthetic.appearance import is_holdout_style

    ds = SyntheticDataset("holdout", 3, 1, seed=0, image_scale=SCALE, world="randomised")
    hold = vary_rig(nuscenes_rig(), np.random.default_rng(0), "holdout").scaled(SCALE)
    for j in range(3):
        s = ds[j]
        assert ds.scene(j).layout.style["family"] == "holdout"
        assert is_holdout_style(ds.scene(j).layout.style)
        np.testing.assert_array_equal(s["intrinsics"], hold.intrinsics)
        np.testing.assert_array_equal(s["cam2ego"], hold.cam2ego)
        assert s["images"][0].shape == (
            round(HOLDOUT_RIG.height * SCALE),
            round(HOLDOUT_RIG.width * SCALE),
            3,
        )
    train = SyntheticDataset("train", 8, 1, seed=0, image_scale=SCALE, world="randomised")
    val = SyntheticDataset("val", 8, 1, seed=0, image_scale=SCALE, world="randomised")
    for d in (train, val):
        for j in range(8):
            assert not is_holdout_style(d.scene(j).layout.style)
            assert d.ground_truth(j)["intrinsics"].shape == (6, 3, 3)
            assert not np.allclose(d.ground_truth(j)["intrinsics"], hold.intrinsics)


def test_world_names_the_cache_and_the_source_only_when_randomised(tmp_path):
    cfg = get_config("tiny")
    fixed = DataConfig(train_scenes=2, val_scenes=1, cache_root=str(tmp_path))
    rand = DataConfig(train_scenes=2, val_scenes=1, cache_root=str(tmp_path), world="randomised")
    name = cache_dir_for(fixed, "val", cfg)
    assert "randomised" not in name and name.startswith(str(tmp_path / "synthetic_val_s1x10_seed0_256x144"))
    assert cache_dir_for(rand, "val", cfg) == name.replace("synthetic_val", "synthetic_randomised_val")
    assert cache_dir_for(rand, "holdout", cfg) != cache_dir_for(rand, "val", cfg)
    samples, source = open_split(fixed, "val", cfg)
    assert "world" not in source and samples.world == "fixed"
    samples, source = open_split(rand, "holdout", cfg)
    assert source["world"] == "randomised" and source["split"] == "holdout" and samples.world == "randomised"
    assert "randomised_version" in source
    with pytest.raises(ValueError, match="world"):
        open_split(DataConfig(world="painted"), "val", cfg)
    with pytest.raises(ValueError, match="world"):
        SyntheticDataset("val", world="painted")


def test_the_preview_writes_a_contact_sheet_of_the_randomised_world(tmp_path, capsys):
    import cv2

    from maptr_ros.tools.preview_world import main
    from maptr_ros.viz.sheet import SHEET_CELL_HEIGHT

    out = tmp_path / "sheet.png"
    args = [
        "--world",
        "randomised",
        "--split",
        "holdout",
        "--scale",
        "0.16",
        "--sheet",
        "2",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    sheet = cv2.imread(str(out))
    assert sheet.shape[0] == 2 * (SHEET_CELL_HEIGHT + 4)
    assert sheet.shape[1] == 3 * round(HOLDOUT_RIG.width / HOLDOUT_RIG.height * SHEET_CELL_HEIGHT)
    assert str(out) in capsys.readouterr().out


def test_a_randomised_training_split_can_mix_in_fixed_world_scenes(tmp_path):
    from maptr_ros.train.datasets import ConcatFrames
    from maptr_ros.train.sources import fixed_share
    from maptr_ros.train.trainer import TrainConfig, Trainer

    data = DataConfig(
        train_scenes=2,
        train_frames_per_scene=1,
        cache_root=str(tmp_path),
        world="randomised",
        mix_fixed_scenes=1,
    )
    share = fixed_share(data)
    assert share.world == "fixed" and share.train_scenes == 1 and share.mix_fixed_scenes == 0
    assert fixed_share(DataConfig(mix_fixed_scenes=3)) is None  # the fixed world mixes nothing in
    assert fixed_share(DataConfig(world="randomised")) is None
    tr = Trainer(TrainConfig(out_dir=str(tmp_path / "run"), data=data, progress=False))
    train = tr.prepare_split("train")
    assert isinstance(train, ConcatFrames) and len(train) == 3
    cfg = get_config("tiny")
    rand_dir, fixed_dir = cache_dir_for(data, "train", cfg), cache_dir_for(share, "train", cfg)
    assert [p.cache_dir for p in train.parts] == [rand_dir, fixed_dir]
    fixed = SyntheticDataset("train", 1, 1, seed=0, image_scale=cfg.img_scale)
    assert train[2]["token"] == fixed[0]["token"]  # the fixed scene comes after the randomised ones
    # the same layout (token) drawn in the randomised look first, in the fixed look after
    assert train[0]["token"] == train[2]["token"] and not np.array_equal(
        train[0]["images"], train[2]["images"]
    )
    np.testing.assert_allclose(train[2]["intrinsics"], fixed[0]["intrinsics"], rtol=1e-5)
    with pytest.raises(IndexError):
        train[3]
    assert len(train.with_gt(cfg.num_classes)) <= 3
    assert isinstance(tr.prepare_split("val"), type(train.parts[0]))  # val stays randomised only


def test_maptr_train_refuses_mixing_fixed_scenes_into_the_fixed_world(tmp_path, capsys):
    from maptr_ros.tools.train import main

    assert main(["--out", str(tmp_path / "run"), "--mix-fixed-scenes", "5"]) != 0
    assert "--mix-fixed-scenes" in capsys.readouterr().err


GT_DIGESTS = """
import sys
sys.path.insert(0, sys.argv[1])
from test_synthetic_world_splits import _gt_digest
from maptr_ros.data.synthetic import SyntheticDataset
print(_gt_digest(SyntheticDataset("val", 2, 2, seed=5, image_scale=0.16)))
print(_gt_digest(SyntheticDataset("train", 2, 2, seed=5, image_scale=0.16, world="randomised")))
print(_gt_digest(SyntheticDataset("train", 1, 3, seed=5, image_scale=0.16, body_tilt_deg=2.0)))
"""


def test_ground_truth_bits_do_not_depend_on_the_cpu_kernels():
    """The ground truth of the fixed world, the randomised world (varied rigs) and the tilted body
    is the same bit for bit with numpy's AVX-512 kernels off and OpenBLAS's generic kernels, the
    code paths other CPUs take (a sample of them: what this machine can switch)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from numpy.core._multiarray_umath import __cpu_features__

    avx512 = [f for f, on in __cpu_features__.items() if on and f.startswith("AVX512")]
    here = str(Path(__file__).parent)
    runs = []
    for extra in ({}, {"NPY_DISABLE_CPU_FEATURES": " ".join(avx512), "OPENBLAS_CORETYPE": "Prescott"}):
        env = {
            k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")
        }
        out = subprocess.run(
            [sys.executable, "-c", GT_DIGESTS, here],
            env={**env, **extra},
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        runs.append(out.stdout.split())
    assert len(runs[0]) == 3 and runs[0] == runs[1], runs
    assert runs[0][0] == FIXED_WORLD_GT_SHA256["val"]
