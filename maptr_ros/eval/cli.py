"""What ``maptr-eval`` (:mod:`maptr_ros.tools.eval`) and ``maptr-score-bag`` print and write of
the official metric: the class x threshold table (:func:`format_table`), the metrics JSON with the
official ``NuscMap_chamfer/*`` keys (:func:`metrics_json`), and the class names of a GT file
(:func:`infer_class_names`)."""

from __future__ import annotations

from ..vocabulary import class_name


def infer_class_names(gts: dict, names_in_file: dict) -> list[str]:
    """The 3 official classes, or more when the GT holds higher class ids (centerline = 3)."""
    max_id = max([c for items in gts.values() for c, _ in items] + list(names_in_file) + [2])
    return [names_in_file.get(i, class_name(i)) for i in range(max_id + 1)]


def format_table(metrics: dict) -> str:
    """Per-class x threshold AP table with the class AP and the mAP."""
    names = list(metrics["AP"])
    thrs = list(metrics["AP"][names[0]]) if names else []
    head = (
        f"{'class':<14}{'gts':>7}{'dets':>8}" + "".join(f"{'AP@' + str(t):>9}" for t in thrs) + f"{'AP':>9}"
    )
    lines = [head, "-" * len(head)]
    for n in names:
        lines.append(
            f"{n:<14}{metrics['num_gts'][n]:>7}{metrics['num_dets'][n]:>8}"
            + "".join(f"{metrics['AP'][n][t]:>9.4f}" for t in thrs)
            + f"{metrics['AP_class'][n]:>9.4f}"
        )
    lines.append("-" * len(head))
    lines.append(f"{'mAP':<14}{'':>15}" + " " * 9 * len(thrs) + f"{metrics['mAP']:>9.4f}")
    return "\n".join(lines)


def metrics_json(metrics: dict) -> dict:
    """JSON-able metrics: our keys plus the official ``NuscMap_chamfer/*`` names."""
    out = {
        "mAP": metrics["mAP"],
        "AP_class": metrics["AP_class"],
        "AP": {n: {str(t): v for t, v in per.items()} for n, per in metrics["AP"].items()},
        "num_gts": metrics["num_gts"],
        "num_dets": metrics["num_dets"],
    }
    official = {"NuscMap_chamfer/mAP": metrics["mAP"]}
    for n, ap in metrics["AP_class"].items():
        official[f"NuscMap_chamfer/{n}_AP"] = ap
    for n, per in metrics["AP"].items():
        for t, v in per.items():
            official[f"NuscMap_chamfer/{n}_AP_thr_{t}"] = v
    out["official"] = official
    return out
