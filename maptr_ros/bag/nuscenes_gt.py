"""Map ground truth of a nuScenes key frame in a bag's output frame, and of a whole recording
(``maptr-score-bag REC --nuscenes DATAROOT --version V``).

The ground truth is the official MapTRv2 one (:class:`maptr_ros.data.nuscenes.NuScenesSamples`,
nuscenes-devkit tables and the map expansion, LiDAR-centred patch), the code
``maptr-convert-nuscenes`` writes ``/map/gt`` with (and the lane ground truth of the map's lanes
and lane connectors, ``/map/gt_lanes`` / ``/map/gt_drivable``: :func:`sample_lane_gt`). A key frame is found from an output stamp:
the stamp is one camera's key-frame ``sample_data`` timestamp (the frame set's anchor image), and
the ground truth is expressed in the output frame at that image's time (``base_link`` or
``lidar_top`` at the camera's ego pose, or ``map`` = the nuScenes global frame), on the ground
plane like the node's outputs.
"""

from __future__ import annotations

import numpy as np

from maptr_ros.geometry import invert_rigid, output_from_lidar
from maptr_ros.vocabulary import BASE_FRAME, CLASS_NAMES, LIDAR_FRAME, MAP_FRAME

from . import messages as M
from . import topics as T
from .demo_bag import gt_message


def output_from_ego(calib: dict, cam_index: int, output_frame: str) -> np.ndarray:
    """T_output_ego(t_lidar) (4x4) of a sample (``NuScenesSamples.calibration``): ``map`` =
    global; ``base_link`` / ``lidar_top`` at the ego pose of camera ``cam_index``'s image."""
    ego_at_lidar = calib["ego2global"]
    if output_frame == MAP_FRAME:
        return ego_at_lidar
    if output_frame not in (BASE_FRAME, LIDAR_FRAME):
        raise ValueError(
            f"output frame must be {BASE_FRAME}, {LIDAR_FRAME} or {MAP_FRAME}, not '{output_frame}'"
        )
    out = invert_rigid(calib["cam_ego2global"][cam_index]) @ ego_at_lidar
    return invert_rigid(calib["lidar2ego"]) @ out if output_frame == LIDAR_FRAME else out


def sample_gt(samples, calib: dict, cam_index: int, output_frame: str, identities=None) -> tuple:
    """(GT vectors of the sample (LiDAR frame, official rules; instance ids from ``identities``,
    a :class:`~maptr_ros.data.gt_identity.GtIdentities`, where given), T_output_lidar (4x4))."""
    lidar2global = calib["lidar2global"]
    vectors = samples.map_gt(calib["location"]).vectors(lidar2global, samples.class_ids)
    if identities is not None:
        vectors = identities.assign(vectors, lidar2global)
    return vectors, output_from_lidar(calib["lidar2ego"], output_from_ego(calib, cam_index, output_frame))


def sample_lane_gt(samples, calib: dict, lane_ids=None):
    """Lane ground truth of a sample (:class:`~maptr_ros.lanes.synthetic_gt.LaneGroundTruth` in the
    LiDAR frame of :func:`sample_gt`'s vectors, the same patch; lane ids from ``lane_ids``, a
    :class:`~maptr_ros.lanes.nuscenes_gt.LaneIds`, where given): move it into the output frame
    with :func:`sample_gt`'s T_output_lidar (:func:`maptr_ros.bag.demo_bag.lane_gt_to_messages`)."""
    from maptr_ros.data.nuscenes import official_patch
    from maptr_ros.lanes.nuscenes_gt import lane_ground_truth

    return lane_ground_truth(
        samples.map_gt(calib["location"]), official_patch(calib["lidar2global"]), lane_ids
    )


def keyframe_cameras(nusc) -> dict:
    """{camera key-frame timestamp (ns): (sample token, channel)} of every camera key frame."""
    cams = {s["token"] for s in nusc.sensor if s["modality"] == "camera"}
    channel = {c["token"]: c["channel"] for c in nusc.sensor}
    sensor_of = {c["token"]: c["sensor_token"] for c in nusc.calibrated_sensor}
    out = {}
    for sd in nusc.sample_data:
        sensor = sensor_of[sd["calibrated_sensor_token"]]
        if sd["is_key_frame"] and sensor in cams:
            out[int(sd["timestamp"]) * 1000] = (sd["sample_token"], channel[sensor])
    return out


def nuscenes_gt_source(dataroot: str, version: str):
    """A ground-truth source for :func:`maptr_ros.bag.score.score_bag` (``gt_source``): the
    recording -> (stamp -> [MapElement], frame, class names, model name) of every output stamp
    that is a camera key frame of the dataroot's tables.

    Raises (when called):
        ValueError: no output stamp is a key frame of the tables (one line naming the recording's
            first stamps and the tables).
    """

    def source(rec) -> tuple:
        from maptr_ros.data.gt_identity import GtIdentities
        from maptr_ros.data.nuscenes import NuScenesSamples

        samples = NuScenesSamples(dataroot, version, split="all", load_images=False)
        frames = keyframe_cameras(samples.nusc)
        matched = sorted(s for s in rec.preds if s in frames)
        if not matched:
            first = sorted(rec.preds)[:3]
            raise ValueError(
                f"{dataroot} ({version}): no output stamp of the recording is a camera key frame of "
                f"these tables (stamps {first}...): not a replay of this dataset's scenes"
            )
        frame = rec.pred_frame or BASE_FRAME
        identities, gt = {}, {}
        for stamp in matched:
            token, channel = frames[stamp]
            calib = samples.calibration(token)
            i = [c.upper() for c in calib["cam_names"]].index(channel.upper())
            ids = identities.setdefault(calib["scene_token"], GtIdentities())
            vectors, out_from_lidar = sample_gt(samples, calib, i, frame, ids)
            gt[stamp] = M.elements_of(gt_message(stamp, vectors, out_from_lidar, frame, CLASS_NAMES))
        return gt, frame, list(CLASS_NAMES), T.GT_MODEL_NAME

    return source
