"""Image codecs (raw/compressed -> BGR) and element -> message conversion."""

import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage, Image

from maptr_ros.elements import MapElement
from maptr_ros.ros.convert import (
    elements_to_markers,
    elements_to_msg,
    msg_to_elements,
    ns_to_time,
    time_to_ns,
)
from maptr_ros.ros.image_codec import ImageDecodeError, decode_image_msg, encode_compressed, encode_raw_fields


@pytest.fixture
def bgr():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (18, 32, 3), dtype=np.uint8)
    img[:, :16] = (10, 120, 240)  # a flat patch so JPEG keeps the colour order testable
    return img


@pytest.mark.parametrize("enc", ["bgr8", "rgb8"])
def test_raw_colour_round_trip(bgr, enc):
    out = decode_image_msg(Image(**encode_raw_fields(bgr, enc)))
    np.testing.assert_array_equal(out, bgr)
    assert out.dtype == np.uint8 and out.shape == (18, 32, 3)


def test_mono_and_padded_rows(bgr):
    out = decode_image_msg(Image(**encode_raw_fields(bgr, "mono8")))
    assert out.shape == (18, 32, 3) and np.all(out[..., 0] == out[..., 2])
    padded = np.zeros((18, 100), np.uint8)
    padded[:, :96] = bgr.reshape(18, 96)
    msg = Image(height=18, width=32, encoding="bgr8", step=100, data=padded.tobytes())
    np.testing.assert_array_equal(decode_image_msg(msg), bgr)


def test_compressed_jpeg_png(bgr):
    png = decode_image_msg(CompressedImage(format="png", data=encode_compressed(bgr, "png")))
    np.testing.assert_array_equal(png, bgr)
    jpg = decode_image_msg(
        CompressedImage(format="bgr8; jpeg compressed bgr8", data=encode_compressed(bgr, "jpeg", 95))
    )
    assert np.abs(jpg[5, 5].astype(int) - [10, 120, 240]).max() < 12  # BGR order kept


@pytest.mark.parametrize(
    "msg, match",
    [
        (Image(height=18, width=32, encoding="16UC1", step=64, data=bytes(18 * 64)), "unsupported raw"),
        (Image(height=18, width=32, encoding="bgr8", step=96, data=bytes(100)), "expected 1728"),
        (Image(height=18, width=32, encoding="bgr8", step=50, data=bytes(900)), "step 50"),
        (CompressedImage(format="jpeg", data=b"\xff\xd8\xff garbage"), "undecodable"),
        (CompressedImage(format="jpeg", data=b""), "no data"),
        (CompressedImage(format="theora", data=b"abc"), "unsupported compressed"),
    ],
)
def test_decode_errors_are_clear(msg, match):
    with pytest.raises(ImageDecodeError, match=match):
        decode_image_msg(msg)


def _elements():
    line = np.stack([np.linspace(0, 9, 10), np.zeros(10), np.zeros(10)], 1)
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    return [
        MapElement(0, "divider", 0.9, line, False, False),
        MapElement(1, "ped_crossing", 0.5, square, True, False),
        MapElement(0, "divider", 0.1, line + 1, False, False),
        MapElement(3, "centerline", 0.7, line * 2, False, True),
    ]


def test_elements_msg_round_trip():
    stamp = ns_to_time(1_700_000_000_123_456_789)
    assert time_to_ns(stamp) == 1_700_000_000_123_456_789
    names = ["divider", "ped_crossing", "boundary", "centerline"]
    msg = elements_to_msg(_elements(), stamp, "base_link", names, "tiny", 0.3)
    assert msg.header.frame_id == "base_link" and msg.header.stamp == stamp
    assert list(msg.class_names) == names and msg.model_name == "tiny"
    back = msg_to_elements(msg)
    for a, b in zip(_elements(), back):
        assert (a.class_id, a.class_name, a.closed, a.directed) == (
            b.class_id,
            b.class_name,
            b.closed,
            b.directed,
        )
        np.testing.assert_allclose(a.points, b.points)
        assert abs(a.score - b.score) < 1e-6


def test_markers_deleteall_first_closed_polygons_ns_lifetime():
    stamp = ns_to_time(5_000_000_000)
    arr = elements_to_markers(_elements(), stamp, "base_link", lifetime_s=0.25)
    from visualization_msgs.msg import Marker

    first, rest = arr.markers[0], arr.markers[1:]
    assert first.action == Marker.DELETEALL
    assert len(rest) == 4 and all(m.type == Marker.LINE_STRIP and m.action == Marker.ADD for m in rest)
    assert [m.ns for m in rest] == ["divider", "ped_crossing", "divider", "centerline"]
    assert len({(m.ns, m.id) for m in rest}) == 4  # unique ids per ns
    poly = rest[1]
    assert len(poly.points) == 5 and poly.points[0] == poly.points[-1]
    assert len(rest[0].points) == 10
    assert rest[0].color != rest[1].color and rest[0].color.r == rest[2].color.r
    assert rest[0].lifetime.sec == 0 and rest[0].lifetime.nanosec == 250_000_000
    assert all(m.header.stamp == stamp and m.header.frame_id == "base_link" for m in arr.markers)


def test_reduced_jpeg_decode():
    from maptr_ros.ros.image_codec import decode_compressed, reduction_for

    assert reduction_for(1600, 900, 256, 144) == 4
    assert reduction_for(1600, 900, 800, 450) == 2
    assert reduction_for(320, 180, 256, 144) == 1
    img = np.zeros((900, 1600, 3), np.uint8)
    img[:, 800:] = (0, 0, 255)
    out = decode_compressed("jpeg", encode_compressed(img, "jpeg"), reduction=4)
    assert out.shape == (225, 400, 3) and out[100, 300, 2] > 200 and out[100, 100, 2] < 30
    with pytest.raises(ValueError, match="reduction"):
        decode_compressed("jpeg", b"x", reduction=3)
