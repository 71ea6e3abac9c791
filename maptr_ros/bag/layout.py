"""Which adaptation a bag of another converter needs, found from its topics, and what it lacks.

* Camera topics: when the node's image topics are not all in the bag but more of them are after
  the conventional renaming (``/CAM_FRONT/image_rect_compressed``, ``/cam_front/image_rect``,
  ``/cam_front/raw`` -> ``/cam_front/image_raw[/compressed]``, frame ids lower-cased), the renaming
  is applied as ``--conventional-names`` would.
* Transforms only on ``/tf`` (no ``/tf_static``): the ones that never change are moved to
  ``/tf_static``, as ``--static-from-tf`` would.
* What the node could never get from the bag is one error line naming the bag: a camera without
  camera_info (and no ``rig_file`` to stand in), no transforms at all (and no ``rig_file``).
"""

from __future__ import annotations

import sys

from . import messages as M
from . import topics as T


def node_image_topics(params) -> list[str]:
    """The node's image topics (root namespace), one per camera."""
    template = params.image_topic if params.compressed else params.raw_image_topic
    return [params.topic(template, c) for c in params.cameras]


def _renamed(bag_topics: dict, remap: dict, conventional: bool) -> set:
    out = set()
    for topic, msgtype in bag_topics.items():
        name = T.conventional_topic(topic, msgtype) if conventional else topic
        out.add(remap.get(name, name))
    return out


def detect(reader, params, remap: dict, conventional: bool, static_from_tf: bool) -> tuple[bool, bool]:
    """(conventional names, static from tf) for ``reader``'s bag: the flags given, plus what its
    layout needs (module doc); a note on stderr says what was switched on."""
    notes = []
    if not conventional:
        wanted = node_image_topics(params)
        plain = sum(t in _renamed(reader.topics, remap, False) for t in wanted)
        renamed = sum(t in _renamed(reader.topics, remap, True) for t in wanted)
        if plain < len(wanted) and renamed > plain:
            conventional = True
            notes.append("camera topics renamed and frame ids lower-cased (as --conventional-names)")
    topics = _renamed(reader.topics, remap, conventional)
    if not static_from_tf and T.TF in topics and T.TF_STATIC not in topics:
        static_from_tf = True
        notes.append("constant /tf transforms published on /tf_static (as --static-from-tf)")
    for note in notes:
        print(f"{reader.path}: {note}", file=sys.stderr)
    return conventional, static_from_tf


def check_inputs(reader, adapter, params) -> None:
    """Raise ValueError (one line naming the bag) where the bag cannot give the node what it needs:
    camera_info for every camera whose image topic is there, and transforms, unless the node's
    ``rig_file`` stands in for them."""
    if params.rig_file:
        return
    played = adapter.topics(reader.topics)
    present = set(played)
    unread = f"; not read: {reader.describe_skipped()}" if reader.skipped else ""
    if params.camera_info_topic:
        lacking = [
            c
            for c, image in zip(params.cameras, node_image_topics(params))
            if image in present and params.topic(params.camera_info_topic, c) not in present
        ]
        if lacking:
            raise ValueError(
                f"{reader.path}: camera(s) {lacking} without calibration: no "
                f"{[params.topic(params.camera_info_topic, c) for c in lacking]} in the bag (give "
                f"--node-param rig_file:=RIG.yaml for their intrinsics){unread}"
            )
    if not any(m == M.TF_MESSAGE for t, m in played.items() if t in (T.TF, T.TF_STATIC)):
        raise ValueError(
            f"{reader.path}: no transforms (neither {T.TF} nor {T.TF_STATIC}): the camera mounts "
            f"and ego poses are missing (give --node-param rig_file:=RIG.yaml for the mounts){unread}"
        )
