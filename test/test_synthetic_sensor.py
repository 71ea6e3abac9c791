"""Sensor effects of the randomised synthetic world: each knob does what it says to an image."""

import cv2
import numpy as np
import pytest

from maptr_ros.data.synthetic.sensor import (
    JPEG_PROBABILITY,
    TRAIN_RANGES,
    SensorEffects,
    apply_sensor,
    sample_sensor,
)


def _scene_image(h=144, w=256) -> np.ndarray:
    """A textured test picture: gradients, a bright bar, small checks (edges for blur and JPEG)."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([60 + 0.5 * x, 80 + 0.6 * y, 120 + 0.2 * (x + y)], axis=-1)
    img[((x // 8 + y // 8) % 2 == 0) & (y > h // 2)] += 60
    img[20:30, 40:200] = 230
    img += rng.normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _laplacian_energy(img):
    return float(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32), cv2.CV_32F).var())


def test_identity_effects_change_nothing():
    img = _scene_image()
    out = apply_sensor(img, SensorEffects(), np.random.default_rng(0))
    np.testing.assert_array_equal(out, img)
    assert out is not img


def test_vignetting_darkens_the_corners_not_the_centre():
    img = np.full((90, 160, 3), 200, np.uint8)
    out = apply_sensor(img, SensorEffects(vignetting=0.4), np.random.default_rng(0)).astype(int)
    assert abs(out[45, 80].mean() - 200) <= 1
    assert 200 * 0.6 - 2 <= out[0, 0].mean() <= 200 * 0.6 + 6
    assert out[0, 0].mean() < out[0, 80].mean() < out[45, 80].mean()


def test_blur_removes_detail_more_with_a_larger_sigma():
    img = _scene_image()
    e0 = _laplacian_energy(img)
    e1 = _laplacian_energy(apply_sensor(img, SensorEffects(blur_sigma=0.5), np.random.default_rng(0)))
    e2 = _laplacian_energy(apply_sensor(img, SensorEffects(blur_sigma=0.9), np.random.default_rng(0)))
    assert e2 < e1 < 0.9 * e0


def test_noise_is_drawn_from_the_frame_rng():
    img = np.full((72, 128, 3), 128, np.uint8)
    fx = SensorEffects(noise_std=4.0)
    a = apply_sensor(img, fx, np.random.default_rng(1))
    b = apply_sensor(img, fx, np.random.default_rng(1))
    c = apply_sensor(img, fx, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 3.5 < (a.astype(float) - 128).std() < 4.5
    assert abs(a.astype(float).mean() - 128) < 0.3


def test_jpeg_loses_more_at_a_lower_quality():
    img = _scene_image()
    err = {}
    for q in (95, 35):
        out = apply_sensor(img, SensorEffects(jpeg_quality=q), np.random.default_rng(0))
        assert out.shape == img.shape and out.dtype == np.uint8
        err[q] = np.abs(out.astype(int) - img.astype(int)).mean()
    assert 0 < err[95] < err[35]


def test_white_balance_and_gamma():
    img = np.full((20, 30, 3), 100, np.uint8)
    wb = apply_sensor(img, SensorEffects(white_balance=(1.08, 1.0, 0.92)), np.random.default_rng(0))
    assert tuple(wb[0, 0]) == (108, 100, 92)
    bright = apply_sensor(img, SensorEffects(gamma=1.25), np.random.default_rng(0))
    dark = apply_sensor(img, SensorEffects(gamma=0.8), np.random.default_rng(0))
    assert dark[0, 0, 0] < 100 < bright[0, 0, 0]
    assert bright[0, 0, 0] == round(255 * (100 / 255) ** (1 / 1.25))
    black = np.zeros((4, 4, 3), np.uint8)  # the ends of the range stay put
    np.testing.assert_array_equal(
        apply_sensor(black, SensorEffects(gamma=0.8), np.random.default_rng(0)), black
    )


def test_apply_sensor_refuses_a_non_image():
    with pytest.raises(ValueError, match="uint8 BGR"):
        apply_sensor(np.zeros((4, 4, 3), np.float32), SensorEffects(blur_sigma=1.0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="uint8 BGR"):
        apply_sensor(np.zeros((4, 4), np.uint8), SensorEffects(), np.random.default_rng(0))


@pytest.mark.parametrize("family", ["train", "holdout"])
def test_sample_sensor_draws_within_the_documented_ranges(family):
    rng = np.random.default_rng(7)
    draws = [sample_sensor(rng, family) for _ in range(300)]
    r = TRAIN_RANGES
    for name in ("blur_sigma", "noise_std", "vignetting", "gamma"):
        vals = np.array([getattr(d, name) for d in draws])
        assert r[name][0] <= vals.min() and vals.max() <= r[name][1]
        assert np.ptp(vals) > 0.8 * (r[name][1] - r[name][0])
    wb = np.array([d.white_balance for d in draws])
    assert r["white_balance"][0] <= wb.min() and wb.max() <= r["white_balance"][1]
    jpeg = [d.jpeg_quality for d in draws]
    share = np.mean([q is not None for q in jpeg])
    assert abs(share - JPEG_PROBABILITY) < 0.1
    assert all(r["jpeg_quality"][0] <= q <= r["jpeg_quality"][1] for q in jpeg if q is not None)
    again = sample_sensor(np.random.default_rng(7), family)
    assert again == draws[0]
    with pytest.raises(ValueError, match="family"):
        sample_sensor(rng, "nope")


def test_a_drawn_camera_model_visibly_changes_every_camera_of_a_rendered_frame():
    from maptr_ros.data.synthetic import SyntheticDataset

    s = SyntheticDataset("val", 1, 1, seed=4, image_scale=0.16, with_depth=False)[0]
    fx = sample_sensor(np.random.default_rng(3), "train")
    out = [apply_sensor(im, fx, np.random.default_rng(0)) for im in s["images"]]
    assert all(np.abs(o.astype(int) - im.astype(int)).mean() > 1.0 for o, im in zip(out, s["images"]))
