"""Argoverse 2 logs as rosbag2 MCAP bags (the ``maptr-convert-av2`` tool runs :func:`convert`).

One bag per log (``OUT/<log id>/``), stamped with the log's own timestamps (nanoseconds):

* ``/<ring camera>/image_raw/compressed``: every ring-camera image of the frames the loader keeps
  (:mod:`maptr_ros.data.av2`: complete 7-camera sets), the original JPEG bytes, frame id = the
  camera name (``ring_front_center``);
* ``/<ring camera>/camera_info``: the intrinsics (plumb_bob, no distortion, P = [K | 0]);
* ``/tf_static`` (transient local): ``base_link -> <ring camera>`` and ``base_link -> lidar_top``
  (the identity: the AV2 models' frame is the ego frame);
* ``/tf``: ``map -> base_link`` at every image, from the ego pose nearest to it (city frame);
* ``/map/gt`` per frame: the 3-D map ground truth (AV2 rules, heights kept), stamped like the
  frame's ``ring_front_center`` image, in the output frame at that time (``base_link`` at the
  anchor image's ego pose by default), so outputs and ground truth pair by stamp; ``model_name``
  :data:`maptr_ros.bag.topics.GT_3D_MODEL_NAME` (``maptr-score-bag`` scores it with the 3-D
  Chamfer AP); ``instance_id`` is the element's GT instance, the same in every frame of the log
  (:class:`maptr_ros.data.av2.AV2Identities`: the map element's id where the vector is one
  element, else the nuScenes converter's matching).

A 7-camera model file (``r50_av2_3d``, ``tiny_3d`` or a model trained with the AV2 camera names)
runs on these bags as they are: the node's ``cameras`` (and ``anchor_camera``), left at their
defaults, follow the model file's camera names
(:func:`maptr_ros.ros.model_cameras.follow_model_cameras`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maptr_ros.elements import elements_from_vectors, transform_elements
from maptr_ros.geometry import output_from_lidar
from maptr_ros.vocabulary import AV2_CAM_NAMES, BASE_FRAME, CLASS_NAMES, LIDAR_FRAME, MAP_FRAME

from . import messages as M
from . import topics as T
from .demo_bag import static_transforms
from .io import BagWriter
from .typestore import ELEMENT_ARRAY


def write_log_bag(log, out: Path, output_frame: str = BASE_FRAME, progress: bool = True) -> dict:
    """Convert one :class:`maptr_ros.data.av2.AV2Log` into the bag ``out``; returns counts."""
    from tqdm import tqdm

    from maptr_ros.data.av2 import AV2Identities

    if output_frame not in (BASE_FRAME, LIDAR_FRAME, MAP_FRAME):
        raise ValueError(f"output frame must be {BASE_FRAME}, {LIDAR_FRAME} or {MAP_FRAME}")
    if not len(log):
        raise ValueError(f"{log.dir}: no frame with all 7 ring-camera images")
    custom = {
        "maptr.source": "av2",
        "maptr.scene": log.log_id,
        "maptr.output_frame": output_frame,
        "maptr.anchor_camera": AV2_CAM_NAMES[0],
    }
    counts = {"images": 0, "gt": 0}
    cams = list(AV2_CAM_NAMES)
    t0 = int(log.frames[0][0])
    identities = AV2Identities()  # one GT instance id per map element across the log
    with BagWriter(out, custom) as bag:
        bag.write(T.TF_STATIC, M.TF_MESSAGE, t0, static_transforms(t0, cams, log.cam2ego, np.eye(4)))
        for i in tqdm(range(len(log)), desc=log.log_id, unit="frame", disable=not progress):
            s = log.ground_truth(i)
            stamps = [int(t) for t in log.frames[i]]
            events = sorted(zip(stamps, range(7)))
            for ns, c in events:
                pose = log.ego2city(ns)
                bag.write(
                    T.TF,
                    M.TF_MESSAGE,
                    ns,
                    M.tf_message([M.transform_stamped(ns, MAP_FRAME, BASE_FRAME, pose)]),
                )
                w, h = log.sizes[c]
                bag.write(
                    T.info_topic(cams[c]),
                    M.CAMERA_INFO,
                    ns,
                    M.camera_info(ns, cams[c], log.intrinsics[c], w, h),
                )
                data = Path(s["image_paths"][c]).read_bytes()
                bag.write(
                    T.image_topic(cams[c]),
                    M.COMPRESSED_IMAGE,
                    ns,
                    M.compressed_image(ns, cams[c], data, "jpeg"),
                )
                counts["images"] += 1
            anchor = stamps[0]
            out_from_ego = s["ego2global"] if output_frame == MAP_FRAME else None
            to_out = output_from_lidar(np.eye(4), out_from_ego, ground_plane=False)  # 3-D points
            vectors = identities.assign(s["vectors"], s["ego2global"])
            elements = transform_elements(to_out, elements_from_vectors(vectors, CLASS_NAMES))
            gt = M.element_array(anchor, output_frame, elements, CLASS_NAMES, model_name=T.GT_3D_MODEL_NAME)
            bag.write(T.GT, ELEMENT_ARRAY, anchor, gt)
            counts["gt"] += 1
    return counts


def convert(root, logs, out_dir, output_frame: str = BASE_FRAME, progress: bool = True) -> dict:
    """Convert ``logs`` (log ids under ``root``; all when empty) into ``out_dir/<log id>/`` bags."""
    from maptr_ros.data.av2 import AV2Log, find_logs

    found = {p.name: p for p in find_logs(root)}
    names = list(logs) or sorted(found)
    unknown = [n for n in names if n not in found]
    if unknown:
        raise ValueError(f"{root}: unknown log(s) {unknown}; logs there: {sorted(found)}")
    out_dir = Path(out_dir)
    results = {}
    for name in names:
        log = AV2Log(found[name], load_images=False)
        results[name] = write_log_bag(log, out_dir / name, output_frame, progress)
        print(
            f"wrote {out_dir / name}: {results[name]['images']} images, {results[name]['gt']} ground-truth frames"
        )
    return results
