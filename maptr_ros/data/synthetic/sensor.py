"""Camera sensor effects of the randomised synthetic world.

One :class:`SensorEffects` per scene (one camera model on the car, the same for all its cameras),
drawn by :func:`sample_sensor`; :func:`apply_sensor` applies it to every rendered image, in the
order light meets them: lens vignetting, lens blur, sensor noise (a fresh draw every frame from the
frame's rng), white balance and gamma (the ISP), JPEG compression (the transport).

Both families draw from the same ranges (:data:`TRAIN_RANGES`): the style holdout holds out a
family of appearances (paint, lighting, ground, see ``appearance.py``) and one rig
(``rig_variation.HOLDOUT_RIG``), not a camera model, so its scores measure those two.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FAMILIES = ("train", "holdout")

# name: (low, high) of a uniform draw; jpeg_probability: share of scenes with JPEG compression
TRAIN_RANGES = {
    "blur_sigma": (0.0, 0.9),  # Gaussian lens blur std [px of the rendered image]
    "noise_std": (0.0, 5.0),  # additive Gaussian sensor noise std [grey levels]
    "jpeg_quality": (35, 95),  # cv2 JPEG quality
    "vignetting": (0.0, 0.45),  # darkening in the image corners (fraction)
    "white_balance": (0.92, 1.08),  # per channel gain
    "gamma": (0.8, 1.25),
}
JPEG_PROBABILITY = 0.7


@dataclass(frozen=True)
class SensorEffects:
    """A camera model's image effects; the defaults change nothing.

    ``blur_sigma`` px, ``noise_std`` grey levels, ``jpeg_quality`` 1..100 (None = no compression),
    ``vignetting`` the corner darkening (gain ``1 - v * (r / r_corner)**2``), ``white_balance``
    BGR gains, ``gamma`` (out = 255 * (in / 255) ** (1 / gamma))."""

    blur_sigma: float = 0.0
    noise_std: float = 0.0
    jpeg_quality: int | None = None
    vignetting: float = 0.0
    white_balance: tuple = (1.0, 1.0, 1.0)
    gamma: float = 1.0

    def is_identity(self) -> bool:
        return self == SensorEffects()


def sample_sensor(rng: np.random.Generator, family: str) -> SensorEffects:
    """One camera model of ``family`` (both families share :data:`TRAIN_RANGES`, see the module)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown appearance family {family!r} (expected one of {FAMILIES})")
    r = TRAIN_RANGES
    blur = float(rng.uniform(*r["blur_sigma"]))
    noise = float(rng.uniform(*r["noise_std"]))
    jpeg = int(rng.integers(r["jpeg_quality"][0], r["jpeg_quality"][1] + 1))
    use_jpeg = bool(rng.uniform() < JPEG_PROBABILITY)
    vignetting = float(rng.uniform(*r["vignetting"]))
    wb = tuple(float(g) for g in rng.uniform(*r["white_balance"], 3))
    gamma = float(rng.uniform(*r["gamma"]))
    return SensorEffects(blur, noise, jpeg if use_jpeg else None, vignetting, wb, gamma)


def vignette_gain(height: int, width: int, strength: float) -> np.ndarray:
    """(H, W) float32 gain ``1 - strength * (r / r_corner)**2`` about the image centre."""
    y = (np.arange(height, dtype=np.float32) - (height - 1) / 2.0) / (height / 2.0)
    x = (np.arange(width, dtype=np.float32) - (width - 1) / 2.0) / (width / 2.0)
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 2.0  # 1 at the corners
    return (1.0 - np.float32(strength) * r2).astype(np.float32)


def apply_sensor(img: np.ndarray, effects: SensorEffects, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> (H, W, 3) uint8 BGR with ``effects``; ``rng`` draws the noise (only
    when ``noise_std`` > 0). The identity effects return the image unchanged (a copy)."""
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"apply_sensor expects a uint8 BGR (H, W, 3) image, got {img.dtype} {img.shape}")
    e = effects
    if e.is_identity():
        return img.copy()
    x = img.astype(np.float32)
    h, w = x.shape[:2]
    if e.vignetting > 0:
        x *= vignette_gain(h, w, e.vignetting)[..., None]
    if e.blur_sigma > 0:
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=float(e.blur_sigma), borderType=cv2.BORDER_REFLECT)
    if e.noise_std > 0:
        x += rng.standard_normal(x.shape, dtype=np.float32) * np.float32(e.noise_std)
    if tuple(e.white_balance) != (1.0, 1.0, 1.0):
        x *= np.asarray(e.white_balance, np.float32)
    if e.gamma != 1.0:
        x = 255.0 * np.power(np.clip(x, 0.0, 255.0) / 255.0, np.float32(1.0 / e.gamma))
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if e.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(e.jpeg_quality)])
        if not ok:
            raise RuntimeError("cv2.imencode failed on a rendered image")
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
