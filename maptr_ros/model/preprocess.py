"""Images + calibration -> the network's input tensors (resize, normalise, pad, geometry).

Contract: images are uint8 BGR at any size whose intrinsics match them. Every image is resized
(cv2 bilinear, on float32 as the official loader does) to ``cfg.input_size``, normalised with the config's mean/std (BGR -> RGB), padded
bottom/right with 0 (after normalisation) to a multiple of ``cfg.pad_divisor``.

With ``cfg.pad_square`` (the official AV2 loader) each raw image is first padded bottom/right with
black (0 before normalisation) to a square of its longer side; K does not change, and the image
then counts as that square everywhere below.

Geometry: the official model was trained with K of the *nominal* camera (1600x900 for nuScenes)
and ``img_aug = diag(s, s, 1, 1)`` with ``s = cfg.img_scale``. Whatever size the images arrive
at, the nominal size is defined as ``input_size / img_scale`` and K is rescaled to it, so the
depth net's camera-parameter input is the same as in the official pipeline and the LSS lift
(``inv(img_aug)`` then ``inv(K)``) lands on the right rays. For a 1600x900 image and
``img_scale = 0.5`` this is exactly the official K and img_aug.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import cv2
import numpy as np
import torch

from .config import ModelConfig


def _check_sample(images, calib, where: str):
    if not isinstance(calib, dict):
        raise ValueError(f"{where}: calib must be a dict with intrinsics, cam2ego, lidar2ego")
    for key in ("intrinsics", "cam2ego", "lidar2ego"):
        if key not in calib:
            raise ValueError(f"{where}: calib has no '{key}'")
    n = len(images)
    shapes = {"intrinsics": (n, 3, 3), "cam2ego": (n, 4, 4), "lidar2ego": (4, 4)}
    for key, shape in shapes.items():
        got = np.shape(calib[key])
        if tuple(got) != shape:
            raise ValueError(
                f"{where}: calib['{key}'] has shape {tuple(got)}, expected {shape} for {n} images"
            )
    for i, im in enumerate(images):
        if not isinstance(im, np.ndarray) or im.dtype != np.uint8 or im.ndim != 3 or im.shape[2] != 3:
            desc = (im.dtype, im.shape) if isinstance(im, np.ndarray) else type(im).__name__
            raise ValueError(f"{where}: image {i} must be uint8 BGR (H, W, 3), got {desc}")


@contextmanager
def opencv_single_threaded() -> Iterator[None]:
    """OpenCV on one thread inside the block (its own count again after it). Its thread pool
    costs more than it gains on images of this size: the six resizes of a frame take 40 % less
    time on one thread than on two."""
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def normalization_matrix(cfg: ModelConfig) -> np.ndarray:
    """(3, 4) affine map of a BGR pixel [b, g, r, 1] to the network's normalised channels:
    row c = ``(x_c - mean_c) / std_c`` of channel c (RGB order if ``cfg.to_rgb``)."""
    src = (2, 1, 0) if cfg.to_rgb else (0, 1, 2)
    inv_std = (1.0 / np.asarray(cfg.img_std, np.float64)).astype(np.float32).astype(np.float64)
    m = np.zeros((3, 4))
    for c in range(3):
        m[c, src[c]] = inv_std[c]
        m[c, 3] = -np.float64(np.float32(cfg.img_mean[c])) * inv_std[c]
    return m


def square_hw(image_hw) -> tuple[int, int]:
    """(H, W) -> the (S, S) square of the longer side (``cfg.pad_square``)."""
    side = max(int(image_hw[0]), int(image_hw[1]))
    return side, side


def pad_to_square(im: np.ndarray) -> np.ndarray:
    """(H, W, ...) -> (S, S, ...) with zeros bottom/right (S = max(H, W)); the same array if square."""
    h, w = im.shape[:2]
    if h == w:
        return im
    out = np.zeros((max(h, w), max(h, w)) + im.shape[2:], im.dtype)
    out[:h, :w] = im
    return out


def image_geometry(image_hw, intrinsics: np.ndarray, cfg: ModelConfig):
    """(H0, W0) of an incoming image and its K (3,3) -> (K at nominal size (3,3), img_aug (4,4)).
    With ``cfg.pad_square`` the image counts as its padded square."""
    h0, w0 = square_hw(image_hw) if cfg.pad_square else image_hw
    wi, hi = cfg.input_size
    s = cfg.img_scale
    k = np.diag([wi / w0 / s, hi / h0 / s, 1.0]) @ np.asarray(intrinsics, np.float64)
    aug = np.diag([s, s, 1.0, 1.0])
    return k, aug


class ImageBuffers:
    """The arrays one image set passes through, kept from frame to frame: the float32 copy of
    each incoming image (keyed by its shape), the resized and the normalised image, and the
    batch itself. A fresh multi-megabyte array is fresh pages of memory, and touching them cost
    more than the resize (at 320x180, 4 ms of a 5.5 ms preprocess). The batch is overwritten by
    the next frame: one frame at a time."""

    def __init__(self):
        self._arrays: dict[tuple, np.ndarray] = {}

    def get(self, key: str, shape: tuple) -> np.ndarray:
        """The float32 array of ``shape`` under ``key`` (zeros when first made)."""
        arr = self._arrays.get((key, shape))
        if arr is None:
            arr = self._arrays[(key, shape)] = np.zeros(shape, np.float32)
        return arr


def write_image(
    im: np.ndarray, cfg: ModelConfig, norm: np.ndarray, out: np.ndarray, buffers: ImageBuffers
) -> None:
    """One uint8 BGR image (H, W, 3) -> ``out`` (3, Hp, Wp): resized (bilinear on its float32
    copy), normalised with ``norm`` (:func:`normalization_matrix`: one ``cv2.transform`` pass,
    ten times faster than the same arithmetic in numpy), channels first. The padding of ``out``
    is left as it is (zeros)."""
    wi, hi = cfg.input_size
    if cfg.pad_square:
        im = pad_to_square(im)
    src = buffers.get("float", im.shape)
    np.copyto(src, im)
    if src.shape[:2] != (hi, wi):
        # the official pipeline resizes the float32 image (no uint8 rounding)
        resized = buffers.get("resized", (hi, wi, 3))
        src = cv2.resize(src, (wi, hi), dst=resized, interpolation=cv2.INTER_LINEAR)
    normed = buffers.get("normalised", (hi, wi, 3))
    cv2.transform(src, norm, dst=normed)
    cv2.split(normed, [out[c, :hi, :wi] for c in range(3)])


def preprocess_sample(
    images: Sequence[np.ndarray],
    calib: dict,
    cfg: ModelConfig,
    where: str = "sample",
    buffers: ImageBuffers | None = None,
) -> dict[str, np.ndarray]:
    """One sample -> numpy dict: img (N,3,Hp,Wp) float32, intrinsics (N,3,3), cam2ego (N,4,4),
    lidar2ego (4,4), img_aug (N,4,4) (float32). With ``buffers`` the image arrays, ``img``
    included, are the ones the buffers keep (overwritten by the next call)."""
    _check_sample(images, calib, where)
    wp, hp = cfg.padded_size
    n = len(images)
    buffers = ImageBuffers() if buffers is None else buffers
    img = buffers.get("img", (n, 3, hp, wp))
    ks, augs = np.zeros((n, 3, 3)), np.zeros((n, 4, 4))
    norm = normalization_matrix(cfg)
    with opencv_single_threaded():
        for i, im in enumerate(images):
            write_image(im, cfg, norm, img[i], buffers)
            ks[i], augs[i] = image_geometry(images[i].shape[:2], calib["intrinsics"][i], cfg)
    return {
        "img": img,
        "intrinsics": ks.astype(np.float32),
        "cam2ego": np.asarray(calib["cam2ego"], np.float32),
        "lidar2ego": np.asarray(calib["lidar2ego"], np.float32),
        "img_aug": augs.astype(np.float32),
    }


def collate(samples: list[dict[str, np.ndarray]], device="cpu") -> dict[str, torch.Tensor]:
    """Stack ``preprocess_sample`` outputs into the batch the model takes (torch, leading B)."""
    keys = ("img", "intrinsics", "cam2ego", "lidar2ego", "img_aug")
    if len(samples) == 1:  # a view, not a copy of the images (the node's one frame at a time)
        return {k: torch.from_numpy(samples[0][k][None]).to(device) for k in keys}
    return {k: torch.from_numpy(np.stack([s[k] for s in samples])).to(device) for k in keys}


def preprocess(
    images: Sequence[Sequence[np.ndarray]], calib: Sequence[dict], cfg: ModelConfig, device="cpu"
) -> dict[str, torch.Tensor]:
    """images: list (B) of list (N) uint8 BGR; calib: list (B) of dict(intrinsics (N,3,3),
    cam2ego (N,4,4), lidar2ego (4,4)) -> model batch: img (B,N,3,Hp,Wp), intrinsics (B,N,3,3),
    cam2ego (B,N,4,4), lidar2ego (B,4,4), img_aug (B,N,4,4)."""
    if len(images) != len(calib):
        raise ValueError(f"preprocess: {len(images)} image lists but {len(calib)} calibrations")
    return collate(
        [preprocess_sample(im, c, cfg, f"sample {b}") for b, (im, c) in enumerate(zip(images, calib))], device
    )
