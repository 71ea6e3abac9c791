"""``maptr-import-checkpoint``: an official MapTRv2 checkpoint (mmcv format) -> a maptr_ros model file.

    maptr-import-checkpoint maptrv2_nusc_r50_24e.pth out.pt [--config r50_nusc]

The config is detected from the class count and point size unless ``--config`` names one; every
official key must map onto the model or be a known dead one (:mod:`maptr_ros.model.import_official`),
else the tool names it and exits 1.
"""

from __future__ import annotations

import argparse
import sys

from maptr_ros.cli_errors import cli_main
from maptr_ros.model.config import CONFIG_NAMES
from maptr_ros.model.import_official import import_checkpoint


@cli_main("maptr-import-checkpoint")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="maptr-import-checkpoint", description=__doc__.split("\n\n")[0])
    ap.add_argument("official", help="official MapTRv2 checkpoint (.pth, mmcv format)")
    ap.add_argument("out", help="model file to write (.pt)")
    ap.add_argument(
        "--config",
        choices=CONFIG_NAMES,
        default=None,
        help="model config (default: detected from the class count)",
    )
    ap.add_argument(
        "--trust-pickle", action="store_true", help="allow full unpickling of the checkpoint's metadata"
    )
    args = ap.parse_args(argv)
    out = import_checkpoint(args.official, args.out, args.config, args.trust_pickle)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
