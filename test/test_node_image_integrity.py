"""Damaged JPEGs are decode faults, not silently damaged images, and the strict decoder
gives the same pixels as OpenCV's at every DCT reduction (the node's outputs do not change)."""

import cv2
import numpy as np
import pytest

from maptr_ros.ros.image_codec import ImageDecodeError, decode_compressed, encode_compressed
from maptr_ros.testing.frames import frame_image

_CV2_FLAGS = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4}
_CV2_FLAGS[8] = cv2.IMREAD_REDUCED_COLOR_8


def jpeg(width=320, height=180, quality=90, index=3):
    return encode_compressed(frame_image(1, index, width, height), "jpeg", quality)


def flipped(data: bytes, seed: int, n: int = 3) -> bytes:
    """``n`` bytes of the entropy-coded data inverted (what a bad link or storage does)."""
    rng = np.random.default_rng(seed)
    b = bytearray(data)
    for pos in rng.integers(len(data) // 3, len(data) - 10, n):
        b[pos] ^= 0xFF
    return bytes(b)


@pytest.mark.parametrize("size", [(320, 180), (333, 211), (1600, 900)])
@pytest.mark.parametrize("reduction", [1, 2, 4, 8])
def test_same_pixels_as_opencv(size, reduction):
    for quality, sampling in [
        (90, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420),
        (75, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444),
    ]:
        img = frame_image(2, 7, *size)
        data = cv2.imencode(
            ".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, sampling]
        )[1].tobytes()
        ours = decode_compressed("jpeg", data, reduction)
        theirs = cv2.imdecode(np.frombuffer(data, np.uint8), _CV2_FLAGS[reduction])
        assert ours.shape == theirs.shape and ours.dtype == np.uint8
        np.testing.assert_array_equal(ours, theirs)


def test_grey_jpeg_comes_back_as_bgr():
    data = cv2.imencode(".jpg", frame_image(0, 1, 320, 180)[:, :, 0])[1].tobytes()
    out = decode_compressed("jpeg", data)
    np.testing.assert_array_equal(out, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR))


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda d: d[: len(d) // 2], "undecodable jpeg image"),  # truncated: premature end
        (lambda d: d[: len(d) // 2] + d[-2:], "undecodable jpeg image"),  # half missing, EOI kept
        (lambda d: d[:600] + bytes(len(d) - 600), "undecodable jpeg image"),
        (lambda d: b"\xff\xd8\xff\xe0" + bytes(len(d) // 2), "undecodable jpeg image"),
    ],
)
def test_damaged_jpeg_is_an_error(damage, match):
    data = jpeg()
    with pytest.raises(ImageDecodeError, match=match):
        decode_compressed("jpeg", damage(data))


def test_flipped_bytes_that_libjpeg_warns_about_are_errors():
    """Regression: libjpeg printed 'Corrupt JPEG data: premature end of data segment'
    and OpenCV returned the damaged image. Every damage libjpeg notices is an error now."""
    data = jpeg()
    ref = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    refused = 0
    for seed in range(40):
        bad = flipped(data, seed)
        try:
            out = decode_compressed("jpeg", bad)
        except ImageDecodeError as exc:
            assert "Corrupt JPEG data" in str(exc) or "undecodable" in str(exc)
            refused += 1
            continue
        # what no decoder can notice (JPEG has no checksum) at least decodes as OpenCV does
        np.testing.assert_array_equal(out, cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_COLOR))
    assert refused >= 10, refused  # about 45 % of 3-byte flips desynchronise the decoder
    assert decode_compressed("jpeg", data).shape == ref.shape
