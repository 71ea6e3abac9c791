"""maptr-export: a model file -> an ONNX file or an OpenVINO IR, checked against PyTorch.

    maptr-export MODEL_FILE OUT.onnx [--format onnx]
    maptr-export MODEL_FILE OUT.xml --format openvino [--onnx OUT.onnx]

The graph takes what ``maptr_ros.model.preprocess`` produces (normalised images and camera
parameters, batch 1, static shapes) and returns the last decoder layer's class logits and points;
the decode stays in Python (``maptr_ros.engines``). After writing, the file is run (ONNX Runtime
for ONNX, OpenVINO fp32 for an IR) on a real frame of the synthetic world next to the fp32
PyTorch model; outside the fp32 tolerances (docs/model.md, "Inference engines") the tool exits 1.
``--no-check`` skips that.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from maptr_ros.cli_errors import ToolError, cli_main

PROG = "maptr-export"


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("model_file", help="model file (save_model_file / maptr-import-checkpoint)")
    ap.add_argument("out", help="output file: .onnx, or .xml for --format openvino")
    ap.add_argument("--format", choices=("onnx", "openvino"), default="onnx")
    ap.add_argument("--onnx", help="with --format openvino: keep the intermediate ONNX file here")
    ap.add_argument("--no-check", action="store_true", help="skip the comparison with PyTorch")
    return ap.parse_args(argv)


@cli_main(PROG)
def main(argv=None) -> int:
    args = parse_args(argv)
    from maptr_ros.engines.export import export_onnx, export_openvino
    from maptr_ros.engines.layout import file_sha256
    from maptr_ros.model import load_model_file

    src, out = Path(args.model_file), Path(args.out)
    want = ".onnx" if args.format == "onnx" else ".xml"
    if out.suffix != want:
        raise ToolError(f"{out}: --format {args.format} writes a {want} file")
    model, cfg, _ = load_model_file(str(src))
    sha = file_sha256(src)
    with tempfile.TemporaryDirectory(prefix="maptr_export_") as tmp:
        if args.format == "onnx":
            onnx_path = export_onnx(model, cfg, out, model_sha256=sha)
        else:
            onnx_path = Path(args.onnx) if args.onnx else Path(tmp) / (out.stem + ".onnx")
            export_onnx(model, cfg, onnx_path, model_sha256=sha)
            export_openvino(onnx_path, out)
        print(f"{PROG}: wrote {out} ({cfg.name}, inputs {cfg.num_cams} cameras at {cfg.padded_size})")
    if args.no_check:
        return 0
    from maptr_ros.engines import build_engine
    from maptr_ros.engines.check import check_engine, demo_batch

    backend = "onnxruntime" if args.format == "onnx" else "openvino"
    engine = build_engine(backend, model, cfg, model_file=src, engine_file=out)
    comp, ok = check_engine(engine, model, cfg, demo_batch(cfg))
    print(f"{PROG}: {backend} vs torch fp32 on a synthetic frame: {comp.summary()}")
    if not ok:
        raise ToolError(f"{out}: outputs differ from the PyTorch model beyond the fp32 tolerances")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
