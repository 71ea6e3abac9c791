"""``python -m maptr_ros.tools.nuscenes_gt``: the official MapTRv2 ground truth JSON (and the
per-sample calibration) of a nuScenes split, from a dataroot with the map expansion.

    python -m maptr_ros.tools.nuscenes_gt --dataroot D --version V --split val --out gt.json [--calib-out calib.json]
"""

from __future__ import annotations

import argparse

from maptr_ros.cli_errors import cli_main
from maptr_ros.data.nuscenes import SPLITS, NuScenesSamples
from maptr_ros.vocabulary import CLASS_NAMES


@cli_main("python -m maptr_ros.tools.nuscenes_gt")
def main(argv=None) -> int:
    """``python -m maptr_ros.tools.nuscenes_gt``: write the official GT JSON (and calibration) of a split."""
    ap = argparse.ArgumentParser(prog="python -m maptr_ros.tools.nuscenes_gt", description=main.__doc__)
    ap.add_argument("--dataroot", required=True)
    ap.add_argument("--version", default="v1.0-trainval")
    ap.add_argument("--split", default="val", choices=SPLITS)
    ap.add_argument("--out", required=True, help="GT JSON to write")
    ap.add_argument("--centerline", action="store_true", help="include the centerline class (4 classes)")
    ap.add_argument("--calib-out", help="also write the per-sample calibration JSON here")
    args = ap.parse_args(argv)
    names = CLASS_NAMES if args.centerline else CLASS_NAMES[:3]
    ds = NuScenesSamples(
        args.dataroot,
        args.version,
        split=args.split,
        load_images=False,
        class_ids=tuple(range(len(names))),
    )
    ds.write_gt_json(args.out, names)
    if args.calib_out:
        ds.write_calibration_json(args.calib_out)
    print(f"{len(ds)} samples -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
