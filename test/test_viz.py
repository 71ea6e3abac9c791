"""Pictures: BEV PNG of GT vs predictions and camera overlays."""

import cv2
import numpy as np

from maptr_ros.data.synthetic import SyntheticDataset
from maptr_ros.elements import MapElement, elements_from_vectors
from maptr_ros.viz.bev import draw_bev, save_bev_png
from maptr_ros.viz.cameras import draw_on_cameras
from maptr_ros.viz.tile import save_png, side_by_side, tile_cameras
from maptr_ros.vocabulary import CLASS_COLORS_RGB, CLASS_NAMES, class_color_bgr


def test_one_palette_in_opencv_order():
    """The pictures draw in the vocabulary's colours (RGB palette, BGR for OpenCV)."""
    for i, name in enumerate(CLASS_NAMES):
        r, g, b = CLASS_COLORS_RGB[name]
        assert class_color_bgr(i) == (b, g, r)


def _has_colour(img, bgr, tol=30):
    return np.any(np.all(np.abs(img.astype(int) - np.array(bgr)) < tol, axis=-1))


def test_bev_png_gt_vs_prediction(tmp_path):
    gt = [
        MapElement.make(0, [[-5.0, -20.0], [-5.0, 20.0]]),
        MapElement.make(1, [[-3, 5], [3, 5], [3, 8], [-3, 8], [-3, 5.0]]),
        MapElement.make(2, [[8.0, -30.0], [8.0, 30.0]]),
        MapElement.make(3, [[2.0, -25.0], [2.0, 25.0]]),
    ]
    pred = [
        MapElement.make(0, [[-5.2, -20.0], [-5.2, 20.0]], 0.9),
        MapElement.make(2, [[-9.0, -30.0], [-9.0, 30.0]], 0.2),
    ]
    path = save_bev_png(str(tmp_path / "bev.png"), gt, pred, title="sample", score_threshold=0.3)
    img = cv2.imread(path)
    assert img is not None and img.shape[0] > 500 and img.shape[1] > 500
    half = img.shape[1] // 2
    left, right = img[:, :half], img[:, half:]
    for cls in range(4):
        assert _has_colour(left, class_color_bgr(cls)), cls
    assert _has_colour(right, class_color_bgr(0))
    assert not _has_colour(right[40:-70], class_color_bgr(2), tol=15)  # below the threshold: not drawn
    # the ego car (dark grey) sits in the middle of the panel
    h, w = left.shape[:2]
    assert _has_colour(left[h // 2 - 40 : h // 2 + 40, w // 2 - 20 : w // 2 + 20], (90, 90, 90), tol=5)


def test_camera_overlay_and_tiling(tmp_path):
    ds = SyntheticDataset("train", 1, 1, seed=1, image_scale=0.16)
    s = ds[0]
    gt = elements_from_vectors(s["vectors"])
    drawn = draw_on_cameras(s["images"], s["intrinsics"], s["cam2ego"], s["lidar2ego"], gt)
    changed = [np.any(a != b) for a, b in zip(drawn, s["images"])]
    assert changed[0] and changed[3]  # front and back cameras see the road
    assert all(np.array_equal(a, b) for a, b in zip(ds[0]["images"], s["images"]))  # inputs untouched
    tiled = tile_cameras(drawn, s["cam_names"])
    assert tiled.shape == (2 * 144, 3 * 256, 3)
    pic = side_by_side(tiled, draw_bev(gt))
    path = save_png(str(tmp_path / "sub" / "cams.png"), pic)
    img = cv2.imread(path)
    assert img.shape == pic.shape and img.std() > 20


def test_sample_picture_and_preview_command(tmp_path):
    from maptr_ros.tools.preview_world import main
    from maptr_ros.viz.sample import draw_sample

    out = tmp_path / "preview.png"
    assert main(["--scale", "0.16", "--scene", "1", "--frames", "2", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] >= 480
    assert (tmp_path / "preview_1.png").exists()
    s = SyntheticDataset("val", 2, 2, seed=0, image_scale=0.16)[2]
    pred = [MapElement.make(v["cls"], v["pts"] + 0.5, 0.8) for v in s["vectors"]]
    pic = draw_sample(s, pred)
    assert pic.shape[1] > 3 * 256 and _has_colour(pic, class_color_bgr(2))


def test_planar_elements_are_drawn_on_the_ground():
    """2-D elements (z = 0 in the lidar plane) are drawn at the ground height; the same points given
    in 3-D at that height with planar=False draw the same picture."""
    from maptr_ros.elements import transform_elements
    from maptr_ros.geometry import ground_drop

    s = SyntheticDataset("val", 1, 1, seed=0, image_scale=0.16)[0]
    flat = elements_from_vectors(s["vectors"])
    on_ground = transform_elements(ground_drop(s["lidar2ego"]), flat)
    assert all(np.allclose(e.points[:, 2], -s["lidar2ego"][2, 3]) for e in on_ground)
    args = (s["images"], s["intrinsics"], s["cam2ego"], s["lidar2ego"])
    a = draw_on_cameras(*args, flat)
    b = draw_on_cameras(*args, on_ground, planar=False)
    lifted = draw_on_cameras(*args, flat, planar=False)  # at the lidar's height: elsewhere
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, lifted))
