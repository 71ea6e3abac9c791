"""OpenVINO on the CPU from an exported ONNX file or IR; bf16 through the inference precision hint,
int8 from an NNCF-quantised IR (:mod:`maptr_ros.engines.quantize`)."""

from __future__ import annotations

import numpy as np
import torch

from .layout import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    EngineFileError,
    EngineUnavailableError,
    check_metadata,
    read_onnx_metadata,
    read_openvino_metadata,
)

HINTS = {"fp32": "f32", "bf16": "bf16", "bf16all": "bf16", "int8": "bf16"}
"""precision -> OpenVINO ``INFERENCE_PRECISION_HINT`` of the image part. ``int8``: the quantised
layers run int8 whatever the hint; the float layers of the image part (the LSS depth net, left
out of the quantisation) run in bf16 where the CPU has it (as in ``bf16all``), else f32; the
rest in f32."""

BF16_PART = {"bf16": "/model/img_neck/", "bf16all": "/model/lss/depth_net/", "int8": "/model/lss/depth_net/"}
"""precision -> the last block of the image part that runs in bf16 (ONNX node-name prefix).
``bf16``: backbone + neck (the official mixed-precision policy); ``bf16all``: the LSS depth net
too. What follows (frustum geometry, BEV pooling, BEV convolutions, decoder) runs in f32: with the
bf16 hint on the whole graph OpenVINO runs the geometry and the sampling arithmetic in bf16, and
the outputs move by up to 10 m (OpenVINO 2026.4 ignores per-node fp32 marks there)."""


def _upstream_parameters(outputs) -> list:
    """The Parameter nodes the given node outputs depend on (graph order)."""
    seen, todo, params = set(), [o.get_node() for o in outputs], []
    while todo:
        node = todo.pop()
        if node.get_name() in seen:  # unique names: the Python wrappers are not
            continue
        seen.add(node.get_name())
        if node.get_type_name() == "Parameter":
            params.append(node)
        todo += [i.get_source_output().get_node() for i in node.inputs()]
    return params


def split_model(ov_model, prefix: str):
    """Cut ``ov_model`` after the block whose node names start with ``prefix`` -> (image model:
    its inputs -> ``feats``, head model: ``feats`` + the other inputs -> the outputs). The cut is
    the block's last node (topological order) whose consumers all lie outside it."""
    from openvino import Model
    from openvino import opset13 as ops

    cuts = [
        op
        for op in ov_model.get_ordered_ops()
        if op.get_friendly_name().startswith(prefix)
        and op.get_output_size() == 1
        and op.output(0).get_target_inputs()
        and all(
            not t.get_node().get_friendly_name().startswith(prefix) for t in op.output(0).get_target_inputs()
        )
    ]
    if not cuts:
        raise RuntimeError(f"cannot split the graph after {prefix!r}: no node of that name")
    cut = cuts[-1]  # the block's last node in topological order: its output (the rest are side exits)
    targets = list(cut.output(0).get_target_inputs())
    image = Model([ops.result(cut.output(0))], _upstream_parameters([cut.output(0)]), "image")
    feats = ops.parameter(cut.get_output_partial_shape(0), cut.get_output_element_type(0), name="feats")
    for t in targets:
        t.replace_source_output(feats.output(0))
    results = list(ov_model.get_results())
    head = Model(results, _upstream_parameters([r.output(0) for r in results]), "head")
    return image, head


class OpenVinoEngine:
    """``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32 CPU tensors; latency mode,
    torch's current thread count."""

    name = "openvino"

    def __init__(self, path, cfg, model_sha256: str, precision: str = "fp32"):
        import openvino as ov

        if precision not in HINTS:
            raise EngineUnavailableError(
                f"backend 'openvino' runs {'/'.join(HINTS)} (precision '{precision}')"
            )
        core = ov.Core()
        caps = core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")
        bf16_part = HINTS[precision] == "bf16" and "BF16" in caps  # int8 without bf16: all of it f32
        if HINTS[precision] == "bf16" and not bf16_part and precision != "int8":
            raise EngineUnavailableError(
                f"backend 'openvino' precision '{precision}': this CPU has no bf16 support ({caps})"
            )
        is_onnx = str(path).endswith(".onnx")
        if is_onnx:  # refused before OpenVINO reads it (its errors run over many lines)
            check_metadata(read_onnx_metadata(path), cfg, model_sha256, path)
        try:
            ov_model = core.read_model(str(path))
        except RuntimeError as e:
            first = next((ln for ln in str(e).splitlines() if ln.strip()), type(e).__name__)
            raise EngineFileError(f"{path}: OpenVINO cannot read it ({first.strip()[:200]})") from e
        meta = read_onnx_metadata(path) if is_onnx else read_openvino_metadata(ov_model)
        if not is_onnx:
            check_metadata(meta, cfg, model_sha256, path)
        if (meta.get("maptr.precision") == "int8") != (precision == "int8"):
            kind = "an int8 (quantised) file" if precision != "int8" else "a float file, not quantised"
            raise EngineFileError(f"{path}: {kind}; precision '{precision}' needs the other kind")
        config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_NUM_THREADS": torch.get_num_threads()}
        self.path, self.precision = path, precision
        parts = list(split_model(ov_model, BF16_PART[precision])) if bf16_part else [ov_model]
        hints = ["bf16", "f32"] if len(parts) == 2 else ["f32"]
        self.parts = []
        for part, hint in zip(parts, hints):
            compiled = core.compile_model(part, "CPU", {**config, "INFERENCE_PRECISION_HINT": hint})
            names = [p.get_friendly_name() for p in part.get_parameters()]
            if part is parts[-1]:
                outputs = {k: next(o for o in compiled.outputs if k in o.get_names()) for k in OUTPUT_NAMES}
            else:
                outputs = {"feats": compiled.output(0)}
            self.parts.append((compiled.create_infer_request(), names, outputs))

    def __call__(self, batch):
        values = {k: np.ascontiguousarray(batch[k].detach().cpu().numpy(), np.float32) for k in INPUT_NAMES}
        for request, names, outputs in self.parts:
            result = request.infer({n: values[n] for n in names})
            values.update({k: result[o] for k, o in outputs.items()})
        cls, pts = (np.array(values[k], np.float32) for k in OUTPUT_NAMES)
        return torch.from_numpy(cls), torch.from_numpy(pts)
