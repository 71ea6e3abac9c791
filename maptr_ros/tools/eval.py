"""``maptr-eval``: the official Chamfer AP of a results JSON against a GT JSON.

    maptr-eval --gt nuscenes_map_anns_val.json --pred results.json [--out metrics.json]

Samples pair by ``sample_token`` (any token present in only one file is an error listing it);
the GT file order is the dataset order (it fixes score-tie order). The official code zips the two
lists by position instead, which is the same whenever both files list the samples in one order.
Prints a class x threshold table and writes the metrics (also under the official
``NuscMap_chamfer/...`` keys) as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys

from maptr_ros.cli_errors import ToolError, cli_main
from maptr_ros.eval.chamfer_ap import DEFAULT_THRESHOLDS, evaluate
from maptr_ros.eval.cli import format_table, infer_class_names, metrics_json
from maptr_ros.eval.formats import check_class_ids, read_gt_json, read_results_json


def _tokens(n: int, tokens: list, path: str) -> str:
    return f"{n} token(s) only in {path}: " + ", ".join(tokens[:20]) + (" ..." if n > 20 else "")


@cli_main("maptr-eval")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="maptr-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--gt", required=True, help="official GT JSON ({'GTs': [...]})")
    ap.add_argument("--pred", required=True, help="official results JSON ({'results': [...]})")
    ap.add_argument("--out", help="write the metrics JSON here")
    ap.add_argument(
        "--classes",
        help="comma-separated class names by id (default: from the GT file; "
        "divider,ped_crossing,boundary[,centerline])",
    )
    ap.add_argument(
        "--thresholds",
        default=",".join(map(str, DEFAULT_THRESHOLDS)),
        help="Chamfer thresholds in metres (default 0.5,1.0,1.5)",
    )
    ap.add_argument(
        "--code-size",
        type=int,
        choices=(2, 3),
        default=2,
        help="3: score (x, y, z) points, the official AV2 3-D evaluation (default 2)",
    )
    args = ap.parse_args(argv)
    try:
        thresholds = [float(t) for t in args.thresholds.split(",") if t.strip()]
        if not thresholds or min(thresholds) <= 0:
            raise ValueError
    except ValueError:
        ap.error(f"--thresholds must be positive numbers separated by commas, got {args.thresholds!r}")
    gts, names = read_gt_json(args.gt, args.code_size)
    preds, _meta = read_results_json(args.pred, args.code_size)
    missing = [t for t in gts if t not in preds]
    extra = [t for t in preds if t not in gts]
    if missing or extra:
        parts = [_tokens(len(missing), missing, args.gt)] if missing else []
        parts += [_tokens(len(extra), extra, args.pred)] if extra else []
        raise ToolError(f"{args.gt} and {args.pred} do not pair by sample_token: " + "; ".join(parts))
    class_names = args.classes.split(",") if args.classes else infer_class_names(gts, names)
    check_class_ids(args.pred, preds, class_names)
    metrics = evaluate(gts, preds, class_names, thresholds, progress=True, code_size=args.code_size)
    print(format_table(metrics))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(metrics_json(metrics), fh, indent=2)
        print(f"metrics written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
