"""Camera messages -> BGR numpy images (no cv_bridge on PyPI).

Raw ``sensor_msgs/Image`` with encodings bgr8, rgb8, mono8 (and bgra8/rgba8) and
``sensor_msgs/CompressedImage`` holding JPEG or PNG. The messages are read by attribute only, so
this module imports no ROS package. Every failure raises :class:`ImageDecodeError` naming the
problem, which the node counts and skips.

JPEGs are decoded by libjpeg-turbo through ``simplejpeg`` in strict mode: what libjpeg only warns
about (``Corrupt JPEG data: premature end of data segment``, ``N extraneous bytes before marker``,
bad Huffman codes) is an error here. OpenCV's ``imdecode`` prints those warnings and returns the
damaged image, which the model then used (outputs up to 13 m off). The pixels are the same as
OpenCV's (same library, same DCT and upsampling; checked by a test at every reduction) and the
decode is no slower. A flipped bit that keeps the entropy-coded data decodable cannot be detected
by any decoder: JPEG has no checksum.
"""

from __future__ import annotations

import cv2
import numpy as np
import simplejpeg

from .encodings import DRIVER_ENCODINGS, EncodingError, decode_driver_encoding, packed_rows

# encoding -> (channels, conversion to BGR or None when already BGR)
RAW_ENCODINGS = {
    "bgr8": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "mono8": (1, cv2.COLOR_GRAY2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
}
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")


class ImageDecodeError(ValueError):
    """An image message that cannot be turned into a BGR image (the message says why)."""


def decode_raw(encoding: str, height: int, width: int, step: int, data) -> np.ndarray:
    """Raw image buffer -> BGR uint8 (height, width, 3) without copying when already bgr8.

    Args:
        encoding: ``sensor_msgs/Image.encoding``.
        height, width: image size in pixels.
        step: bytes per row (may include padding).
        data: any buffer (``array.array``, bytes, ndarray).
    """
    enc = encoding.lower()
    if enc not in RAW_ENCODINGS:
        raise ImageDecodeError(
            f"unsupported raw encoding '{encoding}' (supported: {', '.join(RAW_ENCODINGS)})"
        )
    channels, conversion = RAW_ENCODINGS[enc]
    try:
        rows = packed_rows(data, height, width, step, channels, enc)
    except EncodingError as exc:
        raise ImageDecodeError(str(exc)) from None
    img = rows.reshape(height, width, channels) if channels > 1 else rows.reshape(height, width)
    if conversion is None:
        return img if step == width * channels else np.ascontiguousarray(img)
    return cv2.cvtColor(np.ascontiguousarray(img), conversion)


_REDUCED_FLAGS = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


def reduction_for(width: int, height: int, min_width: int, min_height: int) -> int:
    """Largest JPEG decode reduction (1, 2, 4 or 8) keeping the image >= ``min_width x min_height``."""
    for r in (8, 4, 2):
        if -(-width // r) >= min_width and -(-height // r) >= min_height:
            return r
    return 1


def decode_compressed(fmt: str, data, reduction: int = 1) -> np.ndarray:
    """JPEG/PNG bytes -> BGR uint8 (H, W, 3), optionally decoded at 1/``reduction`` size.

    Args:
        fmt: ``sensor_msgs/CompressedImage.format`` (e.g. ``"jpeg"``, ``"bgr8; jpeg compressed
            bgr8"``, ``"png"``; empty = guess from the bytes).
        data: the compressed bytes (any buffer).
        reduction: 1, 2, 4 or 8: JPEGs are then decoded directly at ceil(W / reduction) x
            ceil(H / reduction) (DCT scaling: several times faster than a full decode + resize).
    """
    if reduction not in _REDUCED_FLAGS:
        raise ValueError(f"reduction must be 1, 2, 4 or 8, got {reduction}")
    f = fmt.lower()
    if f and not any(name in f for name in COMPRESSED_FORMATS):
        raise ImageDecodeError(f"unsupported compressed format '{fmt}' (supported: jpeg, png)")
    if "compresseddepth" in f:
        raise ImageDecodeError(f"depth images are not camera images (format '{fmt}')")
    buf = np.frombuffer(data, np.uint8)
    if buf.size == 0:
        raise ImageDecodeError("compressed image has no data")
    if "png" not in f and buf.size >= 3 and buf[0] == 0xFF and buf[1] == 0xD8 and buf[2] == 0xFF:
        return _decode_jpeg(buf, reduction, fmt or "jpeg")
    img = cv2.imdecode(buf, _REDUCED_FLAGS[reduction])
    if img is None:
        raise ImageDecodeError(f"undecodable {fmt or 'compressed'} image ({buf.size} bytes)")
    return img


def _decode_jpeg(buf: np.ndarray, reduction: int, fmt: str) -> np.ndarray:
    """JPEG bytes (uint8 array starting with SOI) -> BGR uint8 (ceil(H / r), ceil(W / r), 3), strict."""
    try:
        height, width, colorspace, _ = simplejpeg.decode_jpeg_header(buf)
        if colorspace not in ("YCbCr", "Gray", "RGB"):
            raise ImageDecodeError(f"unsupported JPEG colour space {colorspace} ({buf.size} bytes)")
        return simplejpeg.decode_jpeg(
            buf,
            colorspace="BGR",
            min_height=-(-height // reduction),
            min_width=-(-width // reduction),
            strict=True,
        )
    except ValueError as exc:
        if isinstance(exc, ImageDecodeError):
            raise
        reason = " ".join(str(exc).split())
        raise ImageDecodeError(f"undecodable {fmt} image ({buf.size} bytes): {reason}") from None


def decode_image_msg(msg, reduction: int = 1) -> np.ndarray:
    """``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` -> BGR uint8 (H, W, 3).

    ``reduction`` applies to compressed images only (raw images come back at full size)."""
    if hasattr(msg, "encoding"):
        if msg.encoding.lower() in DRIVER_ENCODINGS:  # bayer, 4:2:2 YUV, mono16
            try:
                return decode_driver_encoding(
                    msg.encoding, msg.height, msg.width, msg.step, msg.data, bool(msg.is_bigendian)
                )
            except EncodingError as exc:
                raise ImageDecodeError(str(exc)) from None
        return decode_raw(msg.encoding, msg.height, msg.width, msg.step, msg.data)
    if hasattr(msg, "format"):
        return decode_compressed(msg.format, msg.data, reduction)
    raise ImageDecodeError(f"not an image message: {type(msg).__name__}")


def encode_raw_fields(img: np.ndarray, encoding: str = "bgr8") -> dict:
    """BGR uint8 image -> fields of a raw ``sensor_msgs/Image`` (data as bytes: the fast path).

    Returns:
        dict(height, width, encoding, step, is_bigendian, data) ready for ``Image(**fields)``.
    """
    enc = encoding.lower()
    if enc == "bgr8":
        out = img
    elif enc == "rgb8":
        out = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif enc == "mono8":
        out = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    else:
        raise ValueError(f"cannot encode raw '{encoding}' (bgr8, rgb8, mono8)")
    out = np.ascontiguousarray(out)
    h, w = out.shape[:2]
    channels = 1 if out.ndim == 2 else out.shape[2]
    return dict(height=h, width=w, encoding=enc, step=w * channels, is_bigendian=0, data=out.tobytes())


def encode_compressed(img: np.ndarray, fmt: str = "jpeg", quality: int = 90) -> bytes:
    """BGR uint8 image -> JPEG or PNG bytes (for ``CompressedImage.data``)."""
    ext = {"jpeg": ".jpg", "jpg": ".jpg", "png": ".png"}.get(fmt.lower())
    if ext is None:
        raise ValueError(f"cannot encode compressed '{fmt}' (jpeg, png)")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, img, params)
    if not ok:
        raise ValueError(f"OpenCV failed to encode a {img.shape} image as {fmt}")
    return buf.tobytes()
