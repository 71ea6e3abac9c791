"""The AV2 loader on a fixture log the test writes (7 ring cameras, a climbing road): frames,
calibration, 3-D GT by the AV2 rules, GT instance ids across frames, and errors that name the
file."""

import json

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from av2_fixture import LANE_HALF, ROAD_HALF, SLOPE, build_av2_log, map_points

from maptr_ros.data.av2 import AV2FormatError, AV2Identities, AV2Log, find_logs
from maptr_ros.model import get_config
from maptr_ros.train.targets import dense_targets, set_targets
from maptr_ros.vocabulary import AV2_CAM_NAMES, CLASS_IDS


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    return build_av2_log(tmp_path_factory.mktemp("av2"), frames=3)


def test_frames_and_calibration(log_dir):
    log = AV2Log(log_dir)
    assert len(log) == 3 and find_logs(log_dir.parent) == [log_dir]
    s = log[1]
    assert s["cam_names"] == list(AV2_CAM_NAMES) and len(s["images"]) == 7
    assert s["images"][0].shape == (204, 155, 3) and s["images"][1].shape == (155, 204, 3)
    assert s["intrinsics"].shape == (7, 3, 3) and s["cam2ego"].shape == (7, 4, 4)
    assert np.allclose(s["lidar2ego"], np.eye(4))
    assert np.allclose(s["ego2global"][:3, 3], [2.0, 0.0, 2.0 * SLOPE])
    # the front camera looks along ego +x: its optical z axis is the ego x axis
    assert np.allclose(s["cam2ego"][0][:3, 2], [1, 0, 0], atol=1e-9)
    assert s["token"] == f"{log_dir.name}-{log.frames[1][0]}"


def _by_class(vectors):
    out = {}
    for v in vectors:
        out.setdefault(v["cls"], []).append(v["pts"])
    return out


def test_3d_ground_truth_by_the_av2_rules(log_dir):
    vec = _by_class(AV2Log(log_dir, load_images=False).ground_truth(1)["vectors"])
    # divider: the painted centre line once (both lanes list it), x over the whole patch
    (div,) = vec[CLASS_IDS["divider"]]
    assert div.shape[1] == 3 and np.allclose(div[:, 1], 0.0)
    assert div[:, 0].min() == pytest.approx(-30.0) and div[:, 0].max() == pytest.approx(30.0)
    assert np.allclose(div[:, 2], SLOPE * div[:, 0], atol=1e-9)  # the road climbs in the ego frame
    # boundaries: the road edges, open at the patch border (shrunk box), with height
    bnd = vec[CLASS_IDS["boundary"]]
    assert len(bnd) == 2
    for b in bnd:
        assert np.allclose(np.abs(b[:, 1]), ROAD_HALF) and np.allclose(b[:, 2], SLOPE * b[:, 0], atol=1e-9)
        assert abs(b[:, 0]).max() == pytest.approx(29.8)
    # ped crossing: a closed clockwise ring 13..17 m ahead of the ego (which is at x = 2)
    (ped,) = vec[CLASS_IDS["ped_crossing"]]
    assert np.array_equal(ped[0], ped[-1])
    assert ped[:, 0].min() == pytest.approx(13.0) and ped[:, 0].max() == pytest.approx(17.0)
    area2 = np.sum(ped[:-1, 0] * ped[1:, 1] - ped[1:, 0] * ped[:-1, 1])
    assert area2 < 0  # clockwise
    assert np.allclose(ped[:, 2], SLOPE * ped[:, 0], atol=1e-9)
    assert LANE_HALF < ROAD_HALF


def test_samples_feed_the_3d_training_targets(log_dir):
    cfg = get_config("r50_av2_3d")
    s = AV2Log(log_dir)[0]
    t = set_targets(s["vectors"], cfg, rng=np.random.default_rng(0))
    assert t["orders"].shape[1:] == (19, 20, 3)
    z = t["orders"][t["labels"] == CLASS_IDS["divider"]][0, 0, :, 2]
    assert z.max() - z.min() == pytest.approx(60 * SLOPE, rel=1e-5)
    d = dense_targets(s, cfg)  # padded-square geometry for the portrait front camera
    assert d["pv_mask"].shape == (7, 1, 20, 20) and d["bev_mask"].shape == (1, 100, 200)
    assert d["pv_mask"][0].sum() > 0  # the front camera sees the divider and the crossing


def test_incomplete_frame_is_skipped(tmp_path):
    log = build_av2_log(tmp_path, frames=3, skip_camera_frame=1)
    frames = AV2Log(log).frames
    assert len(frames) == 2 and all(len(f) == 7 for f in frames)


def test_bad_files_are_named(tmp_path):
    log = build_av2_log(tmp_path, frames=1)
    (log / "calibration" / "intrinsics.feather").write_bytes(b"not arrow")
    with pytest.raises(AV2FormatError, match=r"intrinsics\.feather: not a feather table"):
        AV2Log(log)
    log2 = build_av2_log(tmp_path / "b", frames=1)
    for p in (log2 / "map").glob("*.json"):
        p.write_text('{"lane_segments": {}}')
    with pytest.raises(AV2FormatError, match=r"log_map_archive_.*json: no 'pedestrian_crossings' table"):
        AV2Log(log2)
    with pytest.raises(AV2FormatError, match="no AV2 logs"):
        find_logs(tmp_path / "nothing")


def test_vectors_name_their_map_element(log_dir):
    vec = AV2Log(log_dir, load_images=False).ground_truth(1)["vectors"]
    sources = {v["cls"]: [] for v in vec}
    for v in vec:
        sources[v["cls"]].append(v["source"])
    assert sources[CLASS_IDS["divider"]] == ["lane_segment 1 left_lane_boundary"]  # listed first by lane 1
    assert sources[CLASS_IDS["ped_crossing"]] == ["pedestrian_crossing 10"]
    assert sources[CLASS_IDS["boundary"]] == [None, None]  # a union of drivable areas: matched


def _ids_by_frame(log, identities):
    out = []
    for i in range(len(log)):
        s = log.ground_truth(i)
        out.append([(v["cls"], v["instance_id"]) for v in identities.assign(s["vectors"], s["ego2global"])])
    return out


def test_instance_ids_are_stable_across_frames_and_distinct(log_dir):
    log = AV2Log(log_dir, load_images=False)
    frames = _ids_by_frame(log, AV2Identities())
    assert len(frames) == 3 and all(f == frames[0] for f in frames)  # same elements, same ids
    ids = [i for _, i in frames[0]]
    assert len(ids) == 4 and len(set(ids)) == 4 and min(ids) >= 1  # divider, crossing, 2 road edges


def test_merged_crossings_and_split_dividers_fall_back_to_matching(tmp_path):
    """Two overlapping crossings are one ring (no single source: matched); a divider that leaves
    the patch and comes back is two pieces of one source (the first takes the source's id, the
    second is matched); every id stays from frame to frame and no two differ in kind."""
    log_dir = build_av2_log(tmp_path, frames=3)
    data = json.loads(next((log_dir / "map").glob("*.json")).read_text())
    data["pedestrian_crossings"]["11"] = {
        "id": 11,
        "edge1": map_points([(18, -ROAD_HALF), (18, ROAD_HALF)]),
        "edge2": map_points([(21, -ROAD_HALF), (21, ROAD_HALF)]),
    }
    bump = [(-40, 12), (-20, 12), (-20, 20), (20, 20), (20, 12), (40, 12)]  # out of the patch at y = 15
    data["lane_segments"]["3"] = {
        "id": 3,
        "left_lane_boundary": map_points(bump),
        "left_lane_mark_type": "SOLID_WHITE",
        "right_lane_boundary": map_points([(x, y - 3) for x, y in bump]),
        "right_lane_mark_type": "NONE",
    }
    next((log_dir / "map").glob("*.json")).write_text(json.dumps(data))
    log = AV2Log(log_dir, load_images=False)
    vec = log.ground_truth(0)["vectors"]
    peds = [v for v in vec if v["cls"] == CLASS_IDS["ped_crossing"]]
    assert len(peds) == 1 and peds[0]["source"] is None  # 15..21 m: one ring of two crossings
    split = [v for v in vec if v["source"] == "lane_segment 3 left_lane_boundary"]
    assert len(split) == 2
    frames = _ids_by_frame(log, AV2Identities())
    assert all(f == frames[0] for f in frames)
    ids = [i for _, i in frames[0]]
    assert len(ids) == len(vec) == 6 and len(set(ids)) == 6
