"""Raw ``sensor_msgs/Image`` encodings that camera drivers send, -> BGR uint8 through OpenCV.

Besides the encodings of :mod:`maptr_ros.ros.image_codec` (bgr8, rgb8, mono8, bgra8, rgba8):

* Bayer mosaics ``bayer_rggb8``, ``bayer_bggr8``, ``bayer_gbrg8``, ``bayer_grbg8`` (the name
  gives the 2x2 pattern from the top-left pixel; OpenCV names a pattern by the second row's
  second and third pixels, hence the crossed table below), demosaiced by ``cv2.cvtColor``
  (bilinear);
* 4:2:2 YUV: ``uyvy`` and its older name ``yuv422`` (U0 Y0 V0 Y1), ``yuyv`` and ``yuv422_yuy2``
  (Y0 U0 Y1 V0), BT.601 limited range as OpenCV converts them;
* ``mono16``: 16-bit grey, scaled to 8 bits by 1/257 (65535 -> 255; a 16-bit image holding an
  8-bit one scaled by 257 comes back exactly), either byte order (``is_bigendian``).

Depth encodings (``16UC1``, ``32FC1``) are not camera images and stay unsupported. No ROS imports.
"""

from __future__ import annotations

import cv2
import numpy as np

BAYER = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}
YUV422 = {
    "uyvy": cv2.COLOR_YUV2BGR_UYVY,
    "yuv422": cv2.COLOR_YUV2BGR_UYVY,
    "yuyv": cv2.COLOR_YUV2BGR_YUYV,
    "yuv422_yuy2": cv2.COLOR_YUV2BGR_YUYV,
}
MONO16 = "mono16"
DRIVER_ENCODINGS = (*BAYER, *YUV422, MONO16)
"""Encodings decoded here (lower case, as ``sensor_msgs/image_encodings`` spells them)."""

BYTES_PER_PIXEL = {**dict.fromkeys(BAYER, 1), **dict.fromkeys(YUV422, 2), MONO16: 2}


class EncodingError(ValueError):
    """A buffer that does not hold an image of its encoding and size."""


def packed_rows(data, height: int, width: int, step: int, bpp: int, encoding: str) -> np.ndarray:
    """The image bytes of a raw buffer (rows of ``step`` bytes) as (height, width * bpp) uint8, row
    padding dropped (a view, no copy).

    Raises:
        EncodingError: an empty size, ``step`` shorter than a row, or a buffer shorter than
            ``step * height``.
    """
    if height <= 0 or width <= 0:
        raise EncodingError(f"empty image size {width}x{height}")
    row = width * bpp
    if step < row:
        raise EncodingError(f"step {step} < width*bytes per pixel {row} for {encoding} {width}x{height}")
    buf = np.frombuffer(data, np.uint8)
    if buf.size < step * height:
        raise EncodingError(
            f"{encoding} {width}x{height}: data has {buf.size} bytes, expected {step * height}"
        )
    return buf[: step * height].reshape(height, step)[:, :row]


def decode_driver_encoding(
    encoding: str, height: int, width: int, step: int, data, is_bigendian: bool = False
) -> np.ndarray:
    """A raw buffer of one of :data:`DRIVER_ENCODINGS` -> BGR uint8 (height, width, 3).

    Raises:
        EncodingError: an encoding not listed here, an odd width for 4:2:2 YUV, an odd size for
            a Bayer mosaic, or a buffer too short for its size.
    """
    enc = encoding.lower()
    if enc not in BYTES_PER_PIXEL:
        raise EncodingError(f"not a driver encoding: '{encoding}'")
    rows = packed_rows(data, height, width, step, BYTES_PER_PIXEL[enc], enc)
    if enc in BAYER:
        if height < 2 or width < 2:
            raise EncodingError(f"{enc} {width}x{height}: a Bayer mosaic needs at least 2x2 pixels")
        return cv2.cvtColor(np.ascontiguousarray(rows), BAYER[enc])
    if enc in YUV422:
        if width % 2:
            raise EncodingError(f"{enc} {width}x{height}: 4:2:2 YUV needs an even width")
        return cv2.cvtColor(np.ascontiguousarray(rows).reshape(height, width, 2), YUV422[enc])
    mono = np.ascontiguousarray(rows).view(">u2" if is_bigendian else "<u2").reshape(height, width)
    grey = cv2.convertScaleAbs(mono.astype(np.uint16), alpha=1.0 / 257.0)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
