"""Small stored goldens of fixed-world renderings, compared with stated tolerances.

Rendered pixels and depths may differ in the last bits between CPUs (OpenCV, numpy and BLAS pick
SIMD kernels per CPU), so the goldens are area-downscaled copies (images uint8, depth float16) and
the comparison allows float noise but no visible change:

* images (0..255): mean |diff| <= 0.5 levels, max |diff| <= 24 levels, at most 0.5 % of the
  downscaled pixels off by more than 3 levels;
* depth [m]: mean |diff| <= 0.02 m, max |diff| <= 5 m (one box-edge pixel flipping in a block),
  at most 0.5 % of the downscaled pixels off by more than 0.1 m (float16 keeps 0.06 m at 150 m).

Regenerate (only when the fixed world's rendering changes on purpose)::

    .venv/bin/python test/synthetic_golden.py
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

GOLDEN = Path(__file__).parent / "data" / "synthetic_fixed_world_golden.npz"
SPLIT_FRAMES = (0, 3)  # one frame of each of the two scenes of SyntheticDataset(split, 2, 2, ...)
SPLIT_FACTOR = 8  # 256x144 -> 32x18
APPEARANCE_FACTOR = 2  # 64x36 -> 32x18


def downscale(images, depth, factor: int) -> tuple:
    """Area-downscaled images (N,h,w,3) uint8 and depth (N,h,w) float16 of images (list (N) of
    (H,W,3) uint8) and depth (N,H,W) float32, h = H // factor, w = W // factor."""
    small_im, small_d = [], []
    for im, d in zip(images, depth, strict=True):
        size = (im.shape[1] // factor, im.shape[0] // factor)
        small_im.append(cv2.resize(im.astype(np.float32), size, interpolation=cv2.INTER_AREA))
        small_d.append(cv2.resize(np.asarray(d, np.float32), size, interpolation=cv2.INTER_AREA))
    return np.clip(np.rint(small_im), 0, 255).astype(np.uint8), np.asarray(small_d).astype(np.float16)


def assert_close_to_golden(images, depth, golden_images, golden_depth, what: str) -> None:
    """Fail (naming ``what``) unless downscaled (images, depth) are within the tolerances of the
    module docstring of the golden."""
    di = np.abs(images.astype(np.float64) - golden_images.astype(np.float64))
    assert di.mean() <= 0.5, f"{what}: images mean |diff| {di.mean():.3f} > 0.5 levels"
    assert di.max() <= 24, f"{what}: images max |diff| {di.max():.0f} > 24 levels"
    assert (di > 3).mean() <= 0.005, f"{what}: {(di > 3).mean():.2%} of image pixels off by > 3 levels"
    dd = np.abs(depth.astype(np.float64) - golden_depth.astype(np.float64))
    assert dd.mean() <= 0.02, f"{what}: depth mean |diff| {dd.mean():.4f} m > 0.02 m"
    assert dd.max() <= 5.0, f"{what}: depth max |diff| {dd.max():.2f} m > 5 m"
    assert (dd > 0.1).mean() <= 0.005, f"{what}: {(dd > 0.1).mean():.2%} of depth pixels off by > 0.1 m"


def render_split(split: str) -> dict:
    """Downscaled images and depth of ``SPLIT_FRAMES`` of SyntheticDataset(split, 2, 2, seed=5,
    image_scale=0.16): {"images": (F,6,18,32,3) uint8, "depth": (F,6,18,32) float16}."""
    from maptr_ros.data.synthetic import SyntheticDataset

    ds = SyntheticDataset(split, 2, 2, seed=5, image_scale=0.16)
    small = [downscale(ds[i]["images"], ds[i]["depth"], SPLIT_FACTOR) for i in SPLIT_FRAMES]
    return {"images": np.stack([s[0] for s in small]), "depth": np.stack([s[1] for s in small])}


def render_appearance_sample() -> dict:
    """Downscaled images (6,18,32,3) and depth (6,18,32) of SyntheticDataset("val", 1, 2,
    image_scale=0.04)[1]."""
    from maptr_ros.data.synthetic import SyntheticDataset

    s = SyntheticDataset("val", 1, 2, image_scale=0.04)[1]
    images, depth = downscale(s["images"], s["depth"], APPEARANCE_FACTOR)
    return {"images": images, "depth": depth}


def load_golden() -> dict:
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


def write_golden() -> None:
    out = {}
    for split in ("train", "val"):
        out.update({f"{split}_{k}": v for k, v in render_split(split).items()})
    out.update({f"appearance_{k}": v for k, v in render_appearance_sample().items()})
    np.savez_compressed(GOLDEN, **out)
    print(f"wrote {GOLDEN.name} ({GOLDEN.stat().st_size} bytes)")


if __name__ == "__main__":
    write_golden()
