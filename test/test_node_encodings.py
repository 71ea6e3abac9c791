"""Camera-driver encodings (maptr_ros.ros.encodings) against reference conversions written here:
Bayer mosaics sampled from a known BGR image, BT.601 limited-range 4:2:2 YUV, 16-bit grey."""

import numpy as np
import pytest
from sensor_msgs.msg import Image

from maptr_ros.ros.encodings import DRIVER_ENCODINGS, decode_driver_encoding
from maptr_ros.ros.image_codec import ImageDecodeError, decode_image_msg
from maptr_ros.testing.frames import frame_image

# channel (B=0, G=1, R=2) of the 2x2 pattern, row-major from the top-left pixel
PATTERNS = {
    "bayer_rggb8": (2, 1, 1, 0),
    "bayer_bggr8": (0, 1, 1, 2),
    "bayer_gbrg8": (1, 0, 2, 1),
    "bayer_grbg8": (1, 2, 0, 1),
}


def smooth_image(h=48, w=64):
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.stack([60 + 2 * x, 40 + 3 * y, 200 - x - y], axis=-1)
    return np.clip(img, 0, 255).astype(np.uint8)


def mosaic(bgr, pattern):
    out = np.empty(bgr.shape[:2], np.uint8)
    for k, ch in enumerate(PATTERNS[pattern]):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, ch]
    return out


def yuv422(bgr, order):
    """BT.601 limited range 4:2:2 (chroma of the pixel pair averaged), bytes in ``order``."""
    b, g, r = (bgr[..., i].astype(np.float64) for i in range(3))
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = 128 - 0.148 * r - 0.291 * g + 0.439 * b
    v = 128 + 0.439 * r - 0.368 * g - 0.071 * b
    u2, v2 = (u[:, 0::2] + u[:, 1::2]) / 2, (v[:, 0::2] + v[:, 1::2]) / 2
    planes = {"Y0": y[:, 0::2], "Y1": y[:, 1::2], "U": u2, "V": v2}
    names = ("U", "Y0", "V", "Y1") if order == "uyvy" else ("Y0", "U", "Y1", "V")
    out = np.stack([planes[n] for n in names], axis=-1)  # (H, W/2, 4)
    return np.clip(np.round(out), 0, 255).astype(np.uint8).reshape(bgr.shape[0], -1)


def msg(encoding, rows, width, big=False):
    rows = np.ascontiguousarray(rows)
    return Image(
        height=rows.shape[0],
        width=width,
        encoding=encoding,
        step=rows.shape[1],
        is_bigendian=int(big),
        data=rows.tobytes(),
    )


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
def test_bayer_keeps_its_samples_and_matches_the_source(pattern):
    bgr = smooth_image()
    out = decode_image_msg(msg(pattern, mosaic(bgr, pattern), bgr.shape[1]))
    assert out.shape == bgr.shape and out.dtype == np.uint8
    inner = (slice(2, -2), slice(2, -2))
    for k, ch in enumerate(PATTERNS[pattern]):  # each pixel keeps the colour it measured
        dy, dx = divmod(k, 2)
        np.testing.assert_array_equal(out[dy::2, dx::2, ch][1:-1, 1:-1], bgr[dy::2, dx::2, ch][1:-1, 1:-1])
    assert np.abs(out[inner].astype(int) - bgr[inner]).max() <= 4  # bilinear on a linear ramp


def test_bayer_of_a_camera_frame_is_close_to_it():
    bgr = frame_image(0, 3, 320, 180)
    out = decode_image_msg(msg("bayer_rggb8", mosaic(bgr, "bayer_rggb8"), 320))
    assert np.abs(out.astype(int) - bgr).mean() < 8


@pytest.mark.parametrize("encoding", ["uyvy", "yuv422", "yuyv", "yuv422_yuy2"])
def test_yuv422_matches_bt601(encoding):
    bgr = smooth_image()
    bgr[:, 1::2] = bgr[:, 0::2]  # one colour per pixel pair: 4:2:2 loses nothing
    order = "uyvy" if encoding in ("uyvy", "yuv422") else "yuyv"
    out = decode_image_msg(msg(encoding, yuv422(bgr, order), bgr.shape[1]))
    assert out.shape == bgr.shape
    assert np.abs(out.astype(int) - bgr).max() <= 3


@pytest.mark.parametrize("big", [False, True])
def test_mono16_scales_to_8_bits(big):
    grey = smooth_image()[..., 1]
    sixteen = grey.astype(np.uint16) * 257
    rows = sixteen.astype(">u2" if big else "<u2").view(np.uint8)
    out = decode_image_msg(msg("mono16", rows, grey.shape[1], big))
    np.testing.assert_array_equal(out, np.repeat(grey[..., None], 3, axis=2))


def test_row_padding_is_dropped():
    bgr = smooth_image()
    rows = np.zeros((bgr.shape[0], bgr.shape[1] + 6), np.uint8)
    rows[:, : bgr.shape[1]] = mosaic(bgr, "bayer_rggb8")
    padded = decode_image_msg(msg("bayer_rggb8", rows, bgr.shape[1]))
    plain = decode_image_msg(msg("bayer_rggb8", mosaic(bgr, "bayer_rggb8"), bgr.shape[1]))
    np.testing.assert_array_equal(padded, plain)


@pytest.mark.parametrize(
    "encoding, width, rows, problem",
    [
        ("yuyv", 5, np.zeros((4, 10), np.uint8), "even width"),
        ("bayer_bggr8", 8, np.zeros((4, 8), np.uint8)[:3], "expected 32"),
        ("mono16", 8, np.zeros((4, 8), np.uint8), "step 8 < width.bytes per pixel 16"),
    ],
)
def test_bad_buffers_are_decode_errors(encoding, width, rows, problem):
    m = msg(encoding, rows, width)
    m.height = 4
    with pytest.raises(ImageDecodeError, match=problem):
        decode_image_msg(m)


def test_every_listed_encoding_decodes():
    for enc in DRIVER_ENCODINGS:
        bpp = 1 if enc.startswith("bayer") else 2
        out = decode_driver_encoding(enc, 4, 4, 4 * bpp, bytes(16 * bpp))
        assert out.shape == (4, 4, 3)
