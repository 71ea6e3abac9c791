"""Scoring a recorded replay (the ``maptr-score-bag`` tool prints :func:`format_report`).

* Accuracy: ``/map/elements`` against ``/map/gt`` (the same bag, or ``--gt BAG``) with the
  official Chamfer AP (:func:`maptr_ros.eval.chamfer_ap.evaluate`; the 3-D one, as the AV2 3-D
  evaluation, where the ground truth says its heights are true: ``model_name``
  :data:`~maptr_ros.bag.topics.GT_3D_MODEL_NAME`, the AV2 bags), paired by header stamp. Every
  ground-truth frame counts: a frame without an output scores as an empty prediction
  (``mAP``); ``mAP_processed`` uses only the frames that have one. Both are in the frame of the
  ground truth (outputs in another frame are moved with the bag's transforms).
* Latency (live replays): receive time of each output minus the time its frame set was complete
  on the wire (the last of its camera images sent by the replay, ``/replay/published``).
* Drops: anchor frame sets sent vs outputs received, and how the node accounts for the rest
  (its ``/diagnostics`` counters: dropped, waiting, incomplete, faults, counted from the last
  message before the recording's first image, so a node that ran earlier replays is counted
  for this one only).
* Temporal figures (:mod:`maptr_ros.eval.temporal`): id switches and fragmentations per 100 frames
  against the GT instance ids, mean point jitter between consecutive frames (ego motion from the
  bag's ``odom`` / ``map`` -> GT frame transforms) and the consistency-aware mAP.
* Lanes and the drivable grid (:mod:`.lane_score`), where the bag (or ``--gt BAG``) carries lane
  ground truth (``/map/gt_lanes``, ``/map/gt_drivable``): lane centerline AP, neighbour links,
  drivable IoU.

Prints a class x threshold table and a summary; ``--json`` writes everything.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from maptr_ros.elements import MapElement, transform_elements
from maptr_ros.eval.chamfer_ap import DEFAULT_THRESHOLDS
from maptr_ros.portable_path import portable_path
from maptr_ros.vocabulary import CLASS_NAMES, MAP_FRAME, ODOM_FRAME, SET_FAULT_KINDS, DiagKey

from . import messages as M
from . import topics as T
from .io import BagReader
from .replay_options import INPUT_PROBLEMS_KEY, STATUS_KEY


class NothingToScore(ValueError):
    """A recording without outputs or without ground truth: no score to report."""


@dataclass
class Recording:
    """What scoring needs from an output bag. Stamps and times are integer nanoseconds."""

    gt: dict[int, list[MapElement]] = field(default_factory=dict)  # stamp -> ground truth
    gt_frame: str = ""
    gt_classes: list = field(default_factory=list)
    gt_model: str = ""  # model_name of the /map/gt messages (T.GT_3D_MODEL_NAME: 3-D ground truth)
    preds: dict[int, list[MapElement]] = field(default_factory=dict)  # stamp -> the node's output
    pred_frame: str = ""
    pred_classes: list = field(default_factory=list)
    received: dict = field(default_factory=dict)  # stamp -> receive (log) time of the output
    duplicates: int = 0
    published: dict = field(default_factory=dict)  # image topic -> [(stamp, send time)]
    diagnostics: dict = field(default_factory=dict)  # the last /diagnostics, flattened
    diagnostics_before: dict = field(default_factory=dict)  # the last one before the first image sent
    custom: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)


def read_recording(path, gt_path=None) -> Recording:
    """Collect ground truth, outputs, the replay log and the last diagnostics of a bag."""
    from maptr_ros.ros.diagnostics import diagnostics_to_dict

    rec = Recording()
    reader = BagReader(path)
    rec.custom, rec.problems = reader.custom_data, reader.problems
    diagnostics = []  # (log time, flattened values)
    for m in reader.messages([T.ELEMENTS, T.REPLAY_LOG, T.DIAGNOSTICS] + ([] if gt_path else [T.GT])):
        msg = m.decode()
        if m.topic == T.ELEMENTS:
            stamp = M.stamp_ns(msg.header)
            if stamp in rec.preds:
                rec.duplicates += 1
                continue
            rec.preds[stamp], rec.received[stamp] = M.elements_of(msg), m.log_time
            rec.pred_frame, rec.pred_classes = msg.header.frame_id, list(msg.class_names)
        elif m.topic == T.GT:
            _add_gt(rec, msg)
        elif m.topic == T.REPLAY_LOG:
            rec.published.setdefault(msg.frame_id, []).append((M.stamp_ns(msg), m.log_time))
        else:
            flat = {}
            for _name, values in diagnostics_to_dict(msg).items():
                flat.update({k: v for k, v in values.items() if k not in ("level", "message")})
            diagnostics.append((m.log_time, flat))
    if diagnostics:
        rec.diagnostics = diagnostics[-1][1]
        first_sent = min((t for sent in rec.published.values() for _, t in sent), default=None)
        before = [d for t, d in diagnostics if first_sent is not None and t < first_sent]
        rec.diagnostics_before = before[-1] if before else {}
    if gt_path:
        gt_reader = BagReader(gt_path)
        rec.problems += gt_reader.problems
        for m in gt_reader.messages([T.GT]):
            _add_gt(rec, m.decode())
    return rec


def _add_gt(rec: Recording, msg) -> None:
    rec.gt[M.stamp_ns(msg.header)] = M.elements_of(msg)
    rec.gt_frame, rec.gt_classes = msg.header.frame_id, list(msg.class_names)
    rec.gt_model = str(msg.model_name)


def _transforms(path):
    """Every transform of the bag in a :class:`~maptr_ros.ros.tf_buffer.TransformBuffer`."""
    from maptr_ros.ros.tf_buffer import TransformBuffer

    tf = TransformBuffer(cache_s=1e7)
    for m in BagReader(path).messages([T.TF, T.TF_STATIC]):
        tf.add_tf_message(m.decode(), static=m.topic == T.TF_STATIC)
    return tf


def _frame_mover(path, rec: Recording, tf=None):
    """stamp -> T_gt_pred (4x4), from the bag's transforms (identity when the frames agree)."""
    if rec.pred_frame == rec.gt_frame or not rec.preds:
        return lambda stamp: np.eye(4)
    tf = tf or _transforms(path)
    return lambda stamp: tf.lookup(rec.gt_frame, rec.pred_frame, stamp)


def _ego_poses(rec: Recording, tf) -> dict:
    """stamp -> pose (4x4) of the GT frame in a fixed frame (odom, else map; identity when the GT
    is in one), None where the bag does not say."""
    from maptr_ros.ros.tf_buffer import TransformError

    if rec.gt_frame in (ODOM_FRAME, MAP_FRAME):
        return dict.fromkeys(rec.gt, np.eye(4))
    out = {}
    for stamp in rec.gt:
        out[stamp] = None
        for fixed in (ODOM_FRAME, MAP_FRAME):
            try:
                out[stamp] = tf.lookup(fixed, rec.gt_frame, stamp)
                break
            except (TransformError, ValueError):
                continue
    return out


def temporal(rec: Recording, mover, tf, class_names, thresholds=DEFAULT_THRESHOLDS) -> dict:
    """Temporal figures over all GT frames in stamp order (:func:`maptr_ros.eval.temporal.temporal_report`)."""
    from maptr_ros.eval.temporal import Frame, temporal_report

    poses = _ego_poses(rec, tf)
    frames = []
    for s in sorted(rec.gt):
        gt = [e for e in rec.gt[s] if e.class_id < len(class_names) and len(e.points) >= 2]
        items = rec.preds.get(s, [])
        preds = transform_elements(mover(s), items) if items else []
        frames.append(Frame(gt, preds, poses[s], s))
    return temporal_report(frames, class_names, thresholds)


def accuracy(rec: Recording, mover, thresholds=DEFAULT_THRESHOLDS) -> dict:
    """Official metric over all GT frames (missing outputs = empty) and over processed frames; 3-D
    (``code_size`` 3) for 3-D ground truth."""
    from maptr_ros.eval.chamfer_ap import evaluate
    from maptr_ros.eval.cli import metrics_json

    names = rec.pred_classes or [n for n in rec.gt_classes if n != "centerline"] or list(CLASS_NAMES[:3])
    code_size = 3 if rec.gt_model == T.GT_3D_MODEL_NAME else 2
    # the metric's own format (maptr_ros.eval): {token: [(cls, pts (n, code_size))]}, [(cls, score, pts)]
    gts = {
        str(s): [
            (e.class_id, e.points[:, :code_size])
            for e in items
            if e.class_id < len(names) and len(e.points) >= 2
        ]
        for s, items in sorted(rec.gt.items())
    }
    preds = {}
    for s in sorted(rec.gt):
        items = rec.preds.get(s, [])
        moved = transform_elements(mover(s), items) if items else []
        preds[str(s)] = [(e.class_id, e.score, e.points[:, :code_size]) for e in moved]
    out = {
        "classes": names,
        "code_size": code_size,
        "frames": len(gts),
        "frames_with_output": sum(s in rec.preds for s in rec.gt),
    }
    if not gts:
        return out
    out["all_frames"] = metrics_json(evaluate(gts, preds, names, thresholds, code_size=code_size))
    done = [t for t in gts if int(t) in rec.preds]
    if done:
        out["processed_frames"] = metrics_json(
            evaluate(
                {t: gts[t] for t in done}, {t: preds[t] for t in done}, names, thresholds, code_size=code_size
            )
        )
    return out


def _percentiles(values_ms) -> dict:
    v = np.asarray(values_ms, dtype=np.float64)
    if v.size == 0:
        return {"count": 0}
    return {
        "count": int(v.size),
        "mean": float(v.mean()),
        "p50": float(np.percentile(v, 50)),
        "p90": float(np.percentile(v, 90)),
        "p99": float(np.percentile(v, 99)),
        "max": float(v.max()),
    }


def _image_topics(rec: Recording) -> tuple[list, str | None]:
    """(image topics of the node's cameras, anchor topic) of a live replay: as the replay recorded
    them (``maptr.camera_topics``, ``maptr.anchor_topic``), else (older recordings) from the
    node's topic template."""
    try:
        played = json.loads(rec.custom.get("maptr.camera_topics", "{}"))
    except json.JSONDecodeError:
        played = {}
    if played:
        topics = [t for t in played.values() if t in rec.published]
        return topics, rec.custom.get("maptr.anchor_topic") or None
    try:
        cams = json.loads(rec.custom.get("maptr.cameras", "[]"))
    except json.JSONDecodeError:
        cams = []
    template = rec.custom.get("maptr.image_topic", "")
    anchor = rec.custom.get("maptr.anchor_camera")
    if cams and template:  # a name under each camera ('{camera}/...' in older recordings)
        from maptr_ros.ros.node_params import NodeParams

        topic = NodeParams().topic  # the replay's rule: relative templates in the root namespace
        topics = [topic(template, c) for c in cams]
        return [t for t in topics if t in rec.published], topic(template, anchor) if anchor else None
    return sorted(rec.published), None


def latency_and_drops(rec: Recording) -> dict:
    """Latency of every output and the fate of every anchor frame set that was sent."""
    if not rec.published:
        return {"live": False, "outputs": len(rec.preds)}
    topics, anchor = _image_topics(rec)
    slop = int(float(rec.custom.get("maptr.sync_slop_s", "0.1")) * 1e9)
    if anchor not in rec.published:
        anchor = topics[0] if topics else None
    sent = {t: np.array(rec.published[t], dtype=np.int64).reshape(-1, 2) for t in topics}
    anchors = {int(s) for s in sent[anchor][:, 0]} if anchor else set()
    latencies = []
    for stamp, recv in rec.received.items():
        complete = None
        for t in topics:
            d = np.abs(sent[t][:, 0] - stamp)
            if d.size and d.min() <= slop:
                t_sent = int(sent[t][np.argmin(d), 1])
                complete = t_sent if complete is None else max(complete, t_sent)
        if complete is not None:
            latencies.append((recv - complete) / 1e6)
    matched = sum(s in anchors for s in rec.preds)
    d, base = rec.diagnostics, rec.diagnostics_before

    def value(values, key):
        try:
            return int(float(values.get(key, 0)))
        except ValueError:
            return 0

    def num(key):
        """The node's count during this recording: its cumulative counter at the end minus the
        one before the first image was sent (a node that ran earlier replays; a counter that went
        down means the node was restarted in between and counts from 0)."""
        last, first = value(d, key), value(base, key)
        return last - first if last >= first else last

    counters = (
        DiagKey.PUBLISHED,
        DiagKey.DROPPED,
        DiagKey.WAITING,
        DiagKey.NO_SUBSCRIBERS,
        DiagKey.SETS_COMPLETE,
        DiagKey.SETS_INCOMPLETE,
    )
    node = {k: num(k) for k in counters}
    node["faults"] = {k: num(k) for k in SET_FAULT_KINDS if num(k)}
    accounted = (
        matched
        + node[DiagKey.DROPPED]
        + node[DiagKey.WAITING]
        + node[DiagKey.NO_SUBSCRIBERS]
        + node[DiagKey.SETS_INCOMPLETE]
        + sum(node["faults"].values())
    )
    node_latency = {}
    prefix = DiagKey.latency("")
    for key, value in d.items():
        if key.startswith(prefix):
            try:
                node_latency[key[len(prefix) :]] = float(value)
            except ValueError:
                pass
    return {
        "live": True,
        "latency_ms": _percentiles(latencies),
        "node_latency_ms": node_latency,
        "anchor_sets_sent": len(anchors),
        "outputs": len(rec.preds),
        "outputs_matching_sent_sets": matched,
        "outputs_not_matching": len(rec.preds) - matched,
        "duplicate_outputs": rec.duplicates,
        "sets_without_output": len(anchors) - matched,
        "node": node,
        "node_reported": bool(d),
        "unaccounted_sets": len(anchors) - accounted,
    }


def input_problems(custom: dict) -> list[str]:
    """Damage of the replay's input bag, as the replay recorded it in ``custom_data``."""
    try:
        value = json.loads(custom.get(INPUT_PROBLEMS_KEY, "[]"))
    except json.JSONDecodeError:
        return [custom[INPUT_PROBLEMS_KEY]]
    return [str(v) for v in value] if isinstance(value, list) else [str(value)]


def score_bag(path, gt_path=None, thresholds=DEFAULT_THRESHOLDS, gt_source=None) -> dict:
    """Everything ``maptr-score-bag`` reports, as a JSON-able dict. ``gt_source``: ground truth
    built elsewhere instead of ``/map/gt``, a function of the :class:`Recording` returning (stamp ->
    [MapElement], frame, class names, model name) (:mod:`maptr_ros.bag.nuscenes_gt`).

    Raises:
        NothingToScore: the recording holds no output (the node published nothing) or there is no
            ground truth; a failed replay.
        BagError: an unreadable bag.
    """
    rec = read_recording(path, gt_path)
    status = rec.custom.get(STATUS_KEY, "")
    if status.startswith("failed"):
        raise NothingToScore(f"{path}: the replay that wrote this recording {status}")
    if not rec.preds:
        raise NothingToScore(
            f"{path}: no {T.ELEMENTS} messages: the node published nothing, there is nothing to score"
            + (f" ({len(rec.gt)} ground-truth frames)" if rec.gt else "")
        )
    if gt_source is not None:
        rec.gt, rec.gt_frame, rec.gt_classes, rec.gt_model = gt_source(rec)
    if not rec.gt:
        raise NothingToScore(
            f"{gt_path or path}: no {T.GT} messages: no ground truth to score against (give --gt BAG)"
        )
    report = {
        "bag": portable_path(path),  # results name no absolute machine path
        "mode": rec.custom.get("maptr.mode", "unknown"),
        "input_bag": portable_path(rec.custom["maptr.input_bag"])
        if rec.custom.get("maptr.input_bag")
        else None,
        "input_problems": input_problems(rec.custom),
        "gt_frame": rec.gt_frame,
        "output_frame": rec.pred_frame,
        "problems": rec.problems,
    }
    tf = _transforms(path)
    mover = _frame_mover(path, rec, tf)
    report["accuracy"] = accuracy(rec, mover, thresholds)
    report["temporal"] = temporal(rec, mover, tf, report["accuracy"]["classes"], thresholds)
    report["timing"] = latency_and_drops(rec)
    from .lane_score import score_lanes

    lanes = score_lanes(path, gt_path)
    if lanes is not None:
        report["lanes"] = lanes
    return report


def format_report(report: dict) -> str:
    """Human-readable summary: AP table (all frames), mAP over processed frames, latency, drops."""
    from maptr_ros.eval.cli import format_table

    acc, tim = report["accuracy"], report["timing"]
    lines = [
        f"bag {report['bag']} ({report['mode']}): {acc['frames']} ground-truth frames, "
        f"{acc['frames_with_output']} with an output"
    ]
    if not acc["frames"]:
        lines.append(f"no {T.GT} in the recording (give --gt BAG): accuracy not measured")
    if "all_frames" in acc:
        m = acc["all_frames"]
        table = {
            "AP": {n: {float(t): v for t, v in per.items()} for n, per in m["AP"].items()},
            "AP_class": m["AP_class"],
            "mAP": m["mAP"],
            "num_gts": m["num_gts"],
            "num_dets": m["num_dets"],
        }
        lines += [
            "",
            f"{'3-D ' if acc.get('code_size') == 3 else ''}Chamfer AP over all ground-truth frames "
            "(a frame without output = no predictions):",
            format_table(table),
        ]
        if "processed_frames" in acc:
            lines.append(
                f"mAP over the {acc['frames_with_output']} processed frames: "
                f"{acc['processed_frames']['mAP']:.4f}"
            )
    tem = report.get("temporal")
    if tem:
        ident, jit = tem["identity"], tem["jitter"]
        j = "n/a" if jit["mean_jitter_m"] is None else f"{jit['mean_jitter_m']:.3f} m"
        lines += [
            f"consistency-aware mAP {tem['consistency_mAP']['mAP']:.4f} (a TP's track follows one GT instance)",
            f"id switches {ident['id_switches']} ({ident['id_switches_per_100']:.1f} per 100 frames), "
            f"fragmentations {ident['fragmentations']} ({ident['fragmentations_per_100']:.1f} per 100 frames) "
            f"over {ident['gt_instances']} GT instances; tracked outputs {tem['tracked_outputs']}",
            f"mean point jitter between consecutive frames {j} over {jit['pairs']} pairs"
            + ("" if jit["ego_motion"] else " (no ego motion in the bag: the ego taken as standing still)"),
        ]
    if tim.get("live"):
        lat = tim["latency_ms"]
        if lat["count"]:
            lines.append(
                f"latency (frame set sent -> output received) over {lat['count']} outputs: "
                f"mean {lat['mean']:.1f} ms, p50 {lat['p50']:.1f}, p90 {lat['p90']:.1f}, "
                f"max {lat['max']:.1f} ms"
            )
        stages = tim.get("node_latency_ms", {})
        if stages:
            lines.append(
                "node's own mean stage latencies (ms): "
                + ", ".join(f"{k} {v:.1f}" for k, v in sorted(stages.items()))
            )
        node = tim["node"]
        lines.append(
            f"frame sets: {tim['anchor_sets_sent']} sent, "
            f"{tim['outputs_matching_sent_sets']} with an output, "
            f"{tim['sets_without_output']} without (node: dropped {node['dropped']}, "
            f"waiting {node['waiting']}, incomplete {node['sets_incomplete']}, "
            f"no subscribers {node['no_subscribers']}, faults {sum(node['faults'].values())}; "
            f"unaccounted {tim['unaccounted_sets']})"
        )
        if tim["outputs_not_matching"] or tim["duplicate_outputs"]:
            lines.append(
                f"WARNING: {tim['outputs_not_matching']} outputs carry a stamp that was "
                f"never sent, {tim['duplicate_outputs']} stamps were output twice"
            )
    else:
        lines.append(f"offline recording: {tim['outputs']} outputs, no latency measured")
    if "lanes" in report:
        from .lane_score import format_lane_report

        divider = acc.get("all_frames", {}).get("AP_class", {}).get("divider")
        lines += format_lane_report(report["lanes"], divider)
    for problem in report.get("input_problems", []):
        lines.append(f"WARNING: damaged input bag: {problem}")
    for problem in report["problems"]:
        lines.append(f"WARNING: {problem}")
    return "\n".join(lines)
