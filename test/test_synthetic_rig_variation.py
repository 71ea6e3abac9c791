"""Rig variation of the randomised synthetic world: ranges, the one holdout rig, and that every rig
knob changes the rendered images but never the ground truth."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.data.synthetic import SyntheticDataset
from maptr_ros.data.synthetic.rig_variation import (
    EXTRINSIC_JITTER_DEG,
    EXTRINSIC_JITTER_M,
    FOCAL_SCALE,
    HEIGHT_OFFSET_M,
    HOLDOUT_RIG,
    PRINCIPAL_SHIFT_PX,
    TRAIN_RESOLUTIONS,
    RigParams,
    apply_rig_params,
    vary_rig,
)

SCALE = 0.16


def _params_of(rig, base):
    """(focal ratio over the width-scaled base, per-camera ego shifts (N,3), rotation angles [deg])."""
    sx = rig.width / base.width
    focal = rig.intrinsics[:, 0, 0] / (base.intrinsics[:, 0, 0] * sx)
    shift = rig.cam2ego[:, :3, 3] - base.cam2ego[:, :3, 3]
    rel = np.einsum("nji,njk->nik", base.cam2ego[:, :3, :3], rig.cam2ego[:, :3, :3])
    angles = np.degrees(np.linalg.norm(Rotation.from_matrix(rel).as_rotvec(), axis=1))
    return focal, shift, angles


def test_train_draws_stay_in_their_ranges_and_keep_the_lidar():
    base = nuscenes_rig()
    rng = np.random.default_rng(0)
    sizes, focals, heights = set(), [], []
    for _ in range(200):
        rig = vary_rig(base, rng, "train")
        assert rig.cam_names == base.cam_names
        np.testing.assert_array_equal(rig.lidar2ego, base.lidar2ego)
        assert (rig.width, rig.height) in TRAIN_RESOLUTIONS
        focal, shift, angles = _params_of(rig, base)
        assert np.ptp(focal) < 1e-9 and FOCAL_SCALE[0] <= focal[0] <= FOCAL_SCALE[1]  # one lens per car
        np.testing.assert_allclose(rig.intrinsics[:, 1, 1] / rig.intrinsics[:, 0, 0], 1.0)  # square pixels
        height = np.median(shift[:, 2])
        assert np.all(np.abs(shift[:, :2]) <= EXTRINSIC_JITTER_M + 1e-12)
        assert np.all(np.abs(shift[:, 2] - height) <= 2 * EXTRINSIC_JITTER_M + 1e-12)
        assert abs(height) <= HEIGHT_OFFSET_M + EXTRINSIC_JITTER_M
        assert np.all(angles <= np.sqrt(3) * EXTRINSIC_JITTER_DEG + 1e-9)
        # principal point: the base one, scaled about the image centre, within the shift
        sx = rig.width / base.width
        cx = (base.intrinsics[:, 0, 2] - base.width / 2) * sx + rig.width / 2
        cy = (base.intrinsics[:, 1, 2] - base.height / 2) * sx + rig.height / 2
        assert np.all(np.abs(rig.intrinsics[:, 0, 2] - cx) <= PRINCIPAL_SHIFT_PX + 1e-9)
        assert np.all(np.abs(rig.intrinsics[:, 1, 2] - cy) <= PRINCIPAL_SHIFT_PX + 1e-9)
        sizes.add((rig.width, rig.height))
        focals.append(focal[0])
        heights.append(height)
    assert sizes == set(TRAIN_RESOLUTIONS)  # every size is drawn
    assert np.ptp(focals) > 0.2 and np.ptp(heights) > 0.3  # the ranges are used, not just their middle


def test_vary_rig_leaves_its_input_alone_and_refuses_an_unknown_family():
    base = nuscenes_rig()
    k0, t0 = base.intrinsics.copy(), base.cam2ego.copy()
    vary_rig(base, np.random.default_rng(1), "train")
    vary_rig(base, np.random.default_rng(1), "holdout")
    np.testing.assert_array_equal(base.intrinsics, k0)
    np.testing.assert_array_equal(base.cam2ego, t0)
    with pytest.raises(ValueError, match="family"):
        vary_rig(base, np.random.default_rng(1), "test")


def test_the_holdout_rig_is_one_fixed_rig_no_train_draw_produces():
    base = nuscenes_rig()
    hold = vary_rig(base, np.random.default_rng(1), "holdout")
    again = vary_rig(base, np.random.default_rng(99), "holdout")
    np.testing.assert_array_equal(hold.intrinsics, again.intrinsics)
    np.testing.assert_array_equal(hold.cam2ego, again.cam2ego)
    assert (hold.width, hold.height) == (HOLDOUT_RIG.width, HOLDOUT_RIG.height)
    focal_h, shift_h, _ = _params_of(hold, base)
    np.testing.assert_allclose(focal_h, HOLDOUT_RIG.focal_scale)
    np.testing.assert_allclose(shift_h, [[0, 0, HOLDOUT_RIG.height_offset_m]] * 6, atol=1e-12)
    rng = np.random.default_rng(2024)
    for _ in range(500):
        rig = vary_rig(base, rng, "train")
        focal, shift, _ = _params_of(rig, base)
        # each of the three holdout properties alone is out of a train draw's reach
        assert (rig.width, rig.height) != (hold.width, hold.height)
        assert abs(focal[0] - focal_h[0]) > 0.04
        assert abs(np.median(shift[:, 2]) - HOLDOUT_RIG.height_offset_m) > 0.1
        # and the field of view of every camera differs by a margin
        fov = 2 * np.arctan(rig.width / 2 / rig.intrinsics[:, 0, 0])
        fov_h = 2 * np.arctan(hold.width / 2 / hold.intrinsics[:, 0, 0])
        vfov = 2 * np.arctan(rig.height / 2 / rig.intrinsics[:, 1, 1])
        vfov_h = 2 * np.arctan(hold.height / 2 / hold.intrinsics[:, 1, 1])
        assert np.all(np.abs(fov - fov_h) > 1e-3) or np.all(np.abs(vfov - vfov_h) > 1e-3)


KNOBS = {
    "extrinsic shift": RigParams(1600, 900, 1.0, 0.0, shift_m=((0.03, -0.03, 0.02),) * 6),
    "extrinsic rotation": RigParams(
        1600, 900, 1.0, 0.0, rotvec=((0.0, np.deg2rad(2.0), np.deg2rad(1.0)),) * 6
    ),
    "rig height": RigParams(1600, 900, 1.0, 0.2),
    "focal length": RigParams(1600, 900, 1.15, 0.0),
    "principal point": RigParams(1600, 900, 1.0, 0.0, principal_shift_px=((6.0, -6.0),) * 6),
    "resolution 4:3": RigParams(1440, 1080, 1.0, 0.0),
}


def test_identity_params_give_the_base_rig():
    base = nuscenes_rig()
    same = apply_rig_params(base, RigParams(1600, 900, 1.0, 0.0))
    np.testing.assert_allclose(same.intrinsics, base.intrinsics, atol=1e-9)
    np.testing.assert_allclose(same.cam2ego, base.cam2ego, atol=1e-12)


@pytest.mark.parametrize("knob", sorted(KNOBS))
def test_each_rig_knob_changes_the_images_and_never_the_ground_truth(knob):
    base = nuscenes_rig()
    plain = SyntheticDataset("train", 1, 2, seed=3, image_scale=SCALE, with_depth=False)
    varied = SyntheticDataset(
        "train", 1, 2, seed=3, image_scale=SCALE, with_depth=False, rig=apply_rig_params(base, KNOBS[knob])
    )
    a, b = plain[1], varied[1]
    for u, v in zip(a["vectors"], b["vectors"], strict=True):
        assert u["cls"] == v["cls"]
        np.testing.assert_array_equal(u["pts"], v["pts"])
    np.testing.assert_array_equal(a["lidar2ego"], b["lidar2ego"])
    if knob.startswith("resolution"):
        assert b["images"][0].shape == (173, 230, 3) and a["images"][0].shape == (144, 256, 3)
    else:
        assert all(x.shape == y.shape for x, y in zip(a["images"], b["images"]))
        diff = [np.abs(x.astype(int) - y.astype(int)).mean() for x, y in zip(a["images"], b["images"])]
        assert min(diff) > 0.5, diff  # every camera sees the change
    assert not np.allclose(a["intrinsics"], b["intrinsics"]) or not np.allclose(a["cam2ego"], b["cam2ego"])


def test_a_varied_sample_carries_the_rig_it_was_rendered_with():
    """The ground depth of the rendered frame, re-derived from the sample's own K and cam2ego."""
    base = nuscenes_rig()
    rig = vary_rig(base, np.random.default_rng(5), "train")
    ds = SyntheticDataset("val", 1, 1, seed=2, image_scale=SCALE, rig=rig)
    ds.scene(0).vehicles = []  # nothing on the ground near the car
    s = ds[0]
    for k in range(6):
        K, T, depth = s["intrinsics"][k], s["cam2ego"][k], s["depth"][k]
        h, w = depth.shape
        assert s["images"][k].shape[:2] == (h, w) == (round(rig.height * SCALE), round(rig.width * SCALE))
        v = h - 2
        us = np.arange(2, w - 2, 3)
        rays = T[:3, :3] @ np.linalg.solve(K, np.stack([us, np.full_like(us, v), np.ones_like(us)]))
        expect = -T[2, 3] / rays[2]  # depth along the optical axis of the ground point (ray z = 1)
        got = depth[v, us]
        ok = np.abs(got - expect) < 0.02 * expect
        assert ok.mean() > 0.95, (k, got[:8], expect[:8])
