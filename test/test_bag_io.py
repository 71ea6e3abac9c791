"""Bags on disk: the demo bag's contents, other writers' bags, damaged bags, scoring of known data."""

import shutil

import numpy as np
import pytest
import yaml

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagError, BagReader, BagWriter
from maptr_ros.bag.score import format_report, score_bag
from maptr_ros.bag.typestore import ELEMENT_ARRAY, typestore
from maptr_ros.geometry import transform_points
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, ROS_CAMERA_NAMES

FRAMES = 12


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "bag"
    info = write_demo_bag(path, frames=FRAMES, image_scale=0.1, kind="crossing", progress=False)
    return path, info


def test_demo_bag_contents(demo):
    path, info = demo
    reader = BagReader(path, strict=True)
    assert (path / "metadata.yaml").is_file()
    cams = T.find_cameras(reader.topics, ROS_CAMERA_NAMES)
    assert [c.name for c in cams] == list(ROS_CAMERA_NAMES)
    msgs = reader.read()
    by_topic = {}
    for m in msgs:
        by_topic.setdefault(m.topic, []).append(m)
    stamps = info["stamps_ns"]
    assert len(stamps) == FRAMES and np.allclose(np.diff(stamps), 1e9 / 12, atol=1e3)  # 12 Hz
    for cam in cams:
        images = [m.decode() for m in by_topic[cam.image]]
        infos = [m.decode() for m in by_topic[cam.info]]
        assert [M.stamp_ns(i.header) for i in images] == stamps
        assert {i.header.frame_id for i in images} == {cam.name}
        import cv2

        img = cv2.imdecode(np.asarray(images[0].data), cv2.IMREAD_COLOR)
        assert img.shape == (infos[0].height, infos[0].width, 3) == (90, 160, 3)
        assert images[0].format == "jpeg"
    # /tf_static once, base_link -> every camera and lidar_top; offered transient local
    static = [m.decode() for m in by_topic[T.TF_STATIC]]
    assert len(static) == 1
    children = {ts.child_frame_id for ts in static[0].transforms}
    assert children == set(ROS_CAMERA_NAMES) | {LIDAR_FRAME}
    assert {ts.header.frame_id for ts in static[0].transforms} == {BASE_FRAME}
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    assert qos[T.TF_STATIC][0]["durability"] == "transient_local"
    assert meta["storage_identifier"] == "mcap"
    # map -> base_link at every image stamp; ground truth at every stamp, in base_link
    tf_stamps = [M.stamp_ns(m.decode().transforms[0].header) for m in by_topic[T.TF]]
    assert tf_stamps == stamps
    gts = [m.decode() for m in by_topic[T.GT]]
    assert [M.stamp_ns(g.header) for g in gts] == stamps
    assert {g.header.frame_id for g in gts} == {BASE_FRAME}
    assert all(len(g.elements) > 0 for g in gts)
    assert {e.class_name for g in gts for e in g.elements} <= {
        "divider",
        "ped_crossing",
        "boundary",
        "centerline",
    }


def test_demo_bag_gt_matches_the_synthetic_world(demo):
    """GT points are the sample's lidar-frame vectors moved into base_link by lidar2ego, on the ground."""
    from maptr_ros.data.synthetic import SyntheticDataset

    path, info = demo
    sample = SyntheticDataset(
        split="val",
        num_scenes=1,
        frames_per_scene=FRAMES,
        seed=0,
        image_scale=0.1,
        with_depth=False,
        kind="crossing",
    )[3]
    gt = [m.decode() for m in BagReader(path).messages([T.GT])][3]
    assert len(gt.elements) == len(sample["vectors"])
    for e, v in zip(gt.elements, sample["vectors"]):
        pts = np.array([(p.x, p.y, p.z) for p in e.points])
        assert e.class_id == v["cls"]
        expected = transform_points(sample["lidar2ego"], v["pts"])
        np.testing.assert_allclose(pts[:, :2], expected[:, :2], atol=1e-9)
        assert np.all(pts[:, 2] == 0.0)  # on the ground plane, like the node's outputs
        assert e.closed == (v["cls"] == 1) and e.directed == (v["cls"] == 3)


def test_other_readers_decode_our_bags(demo):
    """mcap-ros2-support and rclpy read what we write, custom messages included."""
    from maptr_msgs.msg import MapElementArray
    from mcap_ros2.reader import read_ros2_messages
    from rclpy.serialization import deserialize_message

    path, _ = demo
    mcap_file = next(path.glob("*.mcap"))
    n, first_gt = 0, None
    for m in read_ros2_messages(str(mcap_file), topics=[T.GT]):
        n += 1
        first_gt = first_gt or m.ros_msg
    assert n == FRAMES and len(first_gt.elements) > 0
    ours = next(BagReader(path).messages([T.GT]))
    msg = deserialize_message(ours.data, MapElementArray)
    assert len(msg.elements) == len(first_gt.elements)
    assert msg.elements[0].points[0].x == pytest.approx(first_gt.elements[0].points[0].x)


def _gt_copy_bag(src, dst, drop_every=0, shift=0.0):
    """A recording whose /map/elements are the ground truth itself (optionally some missing/shifted)."""
    with BagWriter(dst) as w:
        for i, m in enumerate(BagReader(src).messages([T.GT])):
            w.write_raw(T.GT, m.msgtype, m.log_time, m.data)
            if drop_every and i % drop_every == 0:
                continue
            msg = m.decode()
            for e in msg.elements:
                for p in e.points:
                    p.y += shift
            w.write(T.ELEMENTS, ELEMENT_ARRAY, m.log_time, msg)


def test_ground_truth_as_predictions_scores_100(demo, tmp_path):
    path, _ = demo
    _gt_copy_bag(path, tmp_path / "perfect")
    report = score_bag(tmp_path / "perfect")
    acc = report["accuracy"]
    assert acc["frames"] == acc["frames_with_output"] == FRAMES
    assert acc["all_frames"]["mAP"] == pytest.approx(1.0)
    assert all(v == pytest.approx(1.0) for per in acc["all_frames"]["AP"].values() for v in per.values())
    assert "mAP" in format_report(report)
    # missing outputs count as empty predictions; shifted ones fail the tight threshold
    _gt_copy_bag(path, tmp_path / "partial", drop_every=3)
    partial = score_bag(tmp_path / "partial")["accuracy"]
    assert partial["frames_with_output"] == FRAMES - FRAMES // 3
    assert partial["all_frames"]["mAP"] < 0.9
    assert partial["processed_frames"]["mAP"] == pytest.approx(1.0)
    _gt_copy_bag(path, tmp_path / "shifted", shift=1.0)  # 1 m sideways
    shifted = score_bag(tmp_path / "shifted")["accuracy"]["all_frames"]
    assert shifted["mAP"] < 0.9
    for per in shifted["AP"].values():
        by_thr = [v for _, v in sorted((float(t), v) for t, v in per.items())]
        assert by_thr == sorted(by_thr)  # a looser threshold never scores lower


def test_bag_written_with_mcap_ros2_support(demo, tmp_path):
    """A plain .mcap file (no metadata.yaml) from the mcap + mcap-ros2-support writer."""
    from mcap_ros2.writer import Writer as McapRos2Writer

    path, _ = demo
    store = typestore()
    schema_text = store.generate_msgdef(ELEMENT_ARRAY, ros_version=2)[0]
    image_text = store.generate_msgdef(M.COMPRESSED_IMAGE, ros_version=2)[0]
    gts = [m.decode() for m in BagReader(path).messages([T.GT])]
    out = tmp_path / "other.mcap"
    with open(out, "wb") as f:
        w = McapRos2Writer(f)
        gt_schema = w.register_msgdef("maptr_msgs/msg/MapElementArray", schema_text)
        img_schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", image_text)
        for g in gts:
            stamp = M.stamp_ns(g.header)
            d = {
                "header": {
                    "stamp": {"sec": g.header.stamp.sec, "nanosec": g.header.stamp.nanosec},
                    "frame_id": g.header.frame_id,
                },
                "model_name": "gt",
                "class_names": list(g.class_names),
                "score_threshold": 0.0,
                "elements": [
                    {
                        "class_id": e.class_id,
                        "class_name": e.class_name,
                        "score": 1.0,
                        "points": [{"x": p.x, "y": p.y, "z": p.z} for p in e.points],
                        "closed": e.closed,
                        "directed": e.directed,
                        "instance_id": 0,
                    }
                    for e in g.elements
                ],
            }
            w.write_message(T.GT, gt_schema, d, log_time=stamp, publish_time=stamp)
            w.write_message(T.ELEMENTS, gt_schema, d, log_time=stamp, publish_time=stamp)
            w.write_message(
                "/CAM_FRONT/image_rect_compressed",
                img_schema,
                {"header": d["header"], "format": "jpeg", "data": b"\xff\xd8\xff"},
                log_time=stamp,
                publish_time=stamp,
            )
        # a type no type store knows: decoded from the bag's own schema text
        probe = w.register_msgdef(
            "probe_msgs/msg/Probe",
            "std_msgs/Header header\nfloat64[] values\n"
            + "=" * 80
            + "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n"
            "string frame_id\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n"
            "int32 sec\nuint32 nanosec\n",
        )
        w.write_message(
            "/probe",
            probe,
            {"header": d["header"], "values": [1.5, -2.0]},
            log_time=stamp,
            publish_time=stamp,
        )
        w.finish()
    reader = BagReader(out, strict=True)
    probe_msg = next(reader.messages(["/probe"])).decode()
    assert list(probe_msg.values) == [1.5, -2.0] and probe_msg.header.frame_id == BASE_FRAME
    assert reader.topics[T.GT] == ELEMENT_ARRAY
    assert reader.topics["/CAM_FRONT/image_rect_compressed"] == M.COMPRESSED_IMAGE
    back = [m.decode() for m in reader.messages([T.GT])]
    assert len(back) == len(gts)
    for a, b in zip(back, gts):
        assert [len(e.points) for e in a.elements] == [len(e.points) for e in b.elements]
        np.testing.assert_allclose(M.elements_of(a)[-1].points, M.elements_of(b)[-1].points)
    assert score_bag(out)["accuracy"]["all_frames"]["mAP"] == pytest.approx(1.0)


def test_truncated_and_corrupt_bags(demo, tmp_path):
    path, _ = demo
    full = BagReader(path).read()
    data = next(path.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])  # no metadata.yaml, no index
    reader = BagReader(cut)
    kept = reader.read()
    assert 0 < len(kept) < len(full)
    assert [(m.topic, m.log_time, m.data) for m in kept] == [
        (m.topic, m.log_time, m.data) for m in full[: len(kept)]
    ]
    assert len(reader.problems) == 1 and str(cut / "cut.mcap") in reader.problems[0]
    assert "truncated" in reader.problems[0] and f"kept the {len(kept)} messages" in reader.problems[0]
    with pytest.raises(BagError, match=str(cut / "cut.mcap")) as err:
        BagReader(cut, strict=True).read()
    assert len(err.value.messages) == len(kept)
    # a rosbag2 folder whose file lost its tail keeps its metadata.yaml: same result
    bad = tmp_path / "bad"
    shutil.copytree(path, bad)
    mcap = next(bad.glob("*.mcap"))
    mcap.write_bytes(data[: len(data) // 2])
    assert 0 < len(BagReader(bad).read()) < len(kept)
    # a garbled record length in the middle of an indexed file: reading stops at the damage,
    # the error names the file (record = opcode, u64 length, channel u16, seq u32, 2 x u64 times)
    flipped = bytearray(data)
    record = data.find(full[len(full) // 2].data) - 31
    flipped[record + 1 : record + 9] = b"\xff" * 8
    mcap.write_bytes(bytes(flipped))
    reader = BagReader(bad)
    got = reader.read()
    assert 0 < len(got) < len(full) and reader.problems and str(mcap) in reader.problems[0]
    assert [m.data for m in got] == [m.data for m in full[: len(got)]]
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag")
    with pytest.raises(BagError, match="junk.mcap: not an MCAP file"):
        BagReader(junk)
    with pytest.raises(BagError, match="no such bag"):
        BagReader(tmp_path / "missing")


def test_elements_round_trip_through_messages():
    """MapElement -> MapElementArray -> MapElement keeps class, score, points and shape flags."""
    from maptr_ros.elements import MapElement

    els = [
        MapElement.make(1, [[0, 0], [1, 0], [1, 1]], 0.75, instance_id=7),
        MapElement.make(3, [[0, 0, 0.5], [0, 2, 0.5]], 0.5),
    ]
    msg = M.element_array(123, BASE_FRAME, els, ("divider", "ped_crossing", "boundary", "centerline"))
    back = M.elements_of(
        typestore().deserialize_cdr(typestore().serialize_cdr(msg, ELEMENT_ARRAY), ELEMENT_ARRAY)
    )
    assert [(e.class_id, e.class_name, e.closed, e.directed, e.instance_id) for e in back] == [
        (1, "ped_crossing", True, False, 7),
        (3, "centerline", False, True, 0),
    ]
    assert [e.score for e in back] == [0.75, 0.5]
    np.testing.assert_array_equal(back[1].points, els[1].points)
    assert back[0].points.shape == (3, 3) and np.all(back[0].points[:, 2] == 0)


def test_sqlite3_rosbag2_and_topic_adaptation(demo, tmp_path):
    """rosbag2 sqlite3 storage is read too; camera topics of other converters map to ours."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from maptr_ros.bag.remap import parse_remaps
    from maptr_ros.bag.topics import conventional_topic

    path, _ = demo
    src = list(BagReader(path).messages([T.GT, T.TF]))
    with Writer(tmp_path / "db", version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {
            t: w.add_connection(t, mt, typestore=typestore())
            for t, mt in ((T.GT, ELEMENT_ARRAY), (T.TF, M.TF_MESSAGE))
        }
        for m in src:
            w.write(conns[m.topic], m.log_time, m.data)
    back = BagReader(tmp_path / "db").read()
    assert [(m.topic, m.log_time, m.data) for m in back] == [(m.topic, m.log_time, m.data) for m in src]
    assert (
        conventional_topic("/CAM_FRONT/image_rect_compressed", M.COMPRESSED_IMAGE)
        == "/cam_front/image_raw/compressed"
    )
    assert conventional_topic("/CAM_BACK/camera_info", M.CAMERA_INFO) == "/cam_back/camera_info"
    assert conventional_topic("/CAM_BACK/raw", M.IMAGE) == "/cam_back/image_raw"
    assert conventional_topic("/tf", M.TF_MESSAGE) == "/tf"
    assert parse_remaps(["/a:=/b"]) == {"/a": "/b"}
    with pytest.raises(ValueError, match="OLD:=NEW"):
        parse_remaps(["/a=/b"])


def test_folder_of_several_mcap_files_reads_in_time_order(demo, tmp_path):
    path, _ = demo
    full = BagReader(path).read()
    split = tmp_path / "split"
    split.mkdir()
    with BagWriter(tmp_path / "odd") as a, BagWriter(tmp_path / "even") as b:
        for i, m in enumerate(full):
            (a if i % 2 else b).write_raw(m.topic, m.msgtype, m.log_time, m.data)
    shutil.copy(next((tmp_path / "odd").glob("*.mcap")), split / "part_1.mcap")
    shutil.copy(next((tmp_path / "even").glob("*.mcap")), split / "part_0.mcap")
    merged = BagReader(split).read()
    assert sorted((m.log_time, m.topic, m.data) for m in merged) == sorted(
        (m.log_time, m.topic, m.data) for m in full
    )
    assert [m.log_time for m in merged] == sorted(m.log_time for m in full)


def test_foxglove_file_with_other_topics_and_a_damaged_payload(tmp_path):
    """A protobuf MCAP (mcap-protobuf-support's writer): foxglove types the node does not consume
    are named as not read, a payload that does not decode is a problem naming the file and the
    topic, the messages around it are kept."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from mcap.writer import CompressionType
    from mcap_protobuf.writer import Writer

    path = tmp_path / "fox.mcap"  # uncompressed, no CRCs: a payload can be damaged below
    with path.open("wb") as f, Writer(f, compression=CompressionType.NONE, enable_crcs=False) as w:
        for i in range(3):
            img = CompressedImage(frame_id="cam_front", format="jpeg", data=bytes([i]) * 4)
            img.timestamp.FromNanoseconds(1_000 + i)
            w.write_message(
                "/cam_front/image_rect_compressed", img, log_time=1_000 + i, publish_time=1_000 + i
            )
            w.write_message(
                "/LIDAR_TOP", PointCloud(frame_id="lidar_top"), log_time=1_000 + i, publish_time=1_000 + i
            )
    reader = BagReader(path)
    assert reader.topics == {"/cam_front/image_rect_compressed": M.COMPRESSED_IMAGE}
    assert list(reader.skipped) == ["/LIDAR_TOP"] and "foxglove.PointCloud" in reader.skipped["/LIDAR_TOP"]
    msgs = [m.decode() for m in reader.read()]
    assert [bytes(m.data) for m in msgs] == [bytes([i]) * 4 for i in range(3)]
    assert [M.stamp_ns(m.header) for m in msgs] == [1_000, 1_001, 1_002] and msgs[0].format == "jpeg"
    # the middle image's payload replaced by bytes that are no protobuf message
    data = path.read_bytes()
    good = CompressedImage(frame_id="cam_front", format="jpeg", data=bytes([1]) * 4)
    good.timestamp.FromNanoseconds(1_001)
    at = data.index(good.SerializeToString())
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(
        data[:at] + b"\xff" * len(good.SerializeToString()) + data[at + len(good.SerializeToString()) :]
    )
    reader = BagReader(bad)
    assert [bytes(m.decode().data) for m in reader.read()] == [bytes([0]) * 4, bytes([2]) * 4]
    assert len(reader.problems) == 1 and f"{bad}: /cam_front/image_rect_compressed" in reader.problems[0]
