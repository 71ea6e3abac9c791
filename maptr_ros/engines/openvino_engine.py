"""OpenVINO on the CPU from an exported ONNX file or IR; bf16 through the inference precision hint,
int8 from an NNCF-quantised IR (:mod:`maptr_ros.engines.quantize`).

The part of the graph that depends on the calibration alone (the LSS frustum geometry and its
BEV cell of every frustum point, the depth net's camera-parameter input) is cut out as its own
model (:func:`split_static`) and run only when the calibration changes: a car's rig does not
change from frame to frame, and this is the precomputation BEVPoolv2 makes, here for any graph.
Before that, the BEV pooling's ScatterND becomes an embedding bag per BEV cell
(:mod:`maptr_ros.engines.openvino_bags`), whose sorted points are part of the calibration-only
model."""

from __future__ import annotations

import numpy as np
import torch

from .layout import (
    CALIBRATION_INPUTS,
    INPUT_NAMES,
    OUTPUT_NAMES,
    EngineFileError,
    EngineUnavailableError,
    check_metadata,
    read_onnx_metadata,
    read_openvino_metadata,
)
from .openvino_bags import BAG_CELLS, pool_with_bags
from .openvino_graph import upstream_parameters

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


def _model_of(results, name: str):
    """A Model of the given Result nodes, with the Parameters they depend on."""
    from openvino import Model

    return Model(results, upstream_parameters([r.output(0) for r in results]), name)


def split_model(ov_model, prefix: str):
    """Cut ``ov_model`` after the block whose node names start with ``prefix`` -> (image model:
    its inputs -> ``feats``, head model: ``feats`` + the other inputs -> the outputs). The cut is
    the block's last node (topological order) whose consumers all lie outside it."""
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
    image = _model_of([ops.result(cut.output(0))], "image")
    feats = ops.parameter(cut.get_output_partial_shape(0), cut.get_output_element_type(0), name="feats")
    for t in targets:
        t.replace_source_output(feats.output(0))
    return image, _model_of(list(ov_model.get_results()), "head")


def _dependencies(ordered_ops) -> dict[str, set[str]]:
    """Node name -> the names of the Parameters it depends on (empty for constants)."""
    deps: dict[str, set[str]] = {}
    for op in ordered_ops:
        if op.get_type_name() == "Parameter":
            deps[op.get_friendly_name()] = {op.get_friendly_name()}
        else:
            deps[op.get_friendly_name()] = set().union(
                *(deps[i.get_source_output().get_node().get_friendly_name()] for i in op.inputs())
            )
    return deps


def split_static(ov_model, static_inputs, prefix: str = "static"):
    """Cut out of ``ov_model`` the nodes that depend on ``static_inputs`` (Parameter names) alone
    -> (static model or None, the rest, the names of the rest's new Parameters). The static
    model's outputs are, in order, the values the rest reads from it as those Parameters
    (``{prefix}_0``, ``{prefix}_1``, ...). None and ``ov_model`` itself where nothing depends on
    the static inputs alone."""
    from openvino import opset13 as ops

    ordered = ov_model.get_ordered_ops()
    deps, allowed = _dependencies(ordered), set(static_inputs)
    nodes = [op.get_friendly_name() for op in ordered if op.get_type_name() != "Result"]
    static = {n for n in nodes if deps[n] and deps[n] <= allowed}
    results, names = [], []
    for op in ordered:
        if op.get_friendly_name() not in static or op.get_type_name() == "Parameter":
            continue
        for out in op.outputs():
            readers = [t for t in out.get_target_inputs() if t.get_node().get_friendly_name() not in static]
            if not readers:
                continue
            name = f"{prefix}_{len(names)}"
            param = ops.parameter(out.get_partial_shape(), out.get_element_type(), name=name)
            results.append(ops.result(out))
            for t in readers:
                t.replace_source_output(param.output(0))
            names.append(name)
    if not names:
        return None, ov_model, []
    return _model_of(results, prefix), _model_of(list(ov_model.get_results()), "rest"), names


def _take_static_result(ov_model, name: str) -> str | None:
    """Remove the Result ``name`` from ``ov_model`` where a static value (a Parameter made by
    :func:`split_static`) feeds it -> that value's name (None where the model has no such
    Result); the Parameter goes too where nothing else reads it."""
    for result in ov_model.get_results():
        if name not in result.output(0).get_names() and result.get_friendly_name() != name:
            continue
        source = result.input_value(0).get_node()
        if source.get_type_name() != "Parameter":
            raise RuntimeError(f"{name}: not a value of the calibration-only part")
        ov_model.remove_result(result)
        readers = [
            t for t in source.output(0).get_target_inputs() if t.get_node().get_name() != result.get_name()
        ]
        if not readers:
            ov_model.remove_parameter(source)
        return source.get_friendly_name()
    return None


def _parameter_names(ov_model) -> list[str]:
    return [p.get_friendly_name() for p in ov_model.get_parameters()]


class OpenVinoEngine:
    """``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32 CPU tensors; latency mode,
    torch's current thread count. ``static``: the calibration-only models (run when the
    calibration inputs change); ``parts``: the image part (bf16 where it runs in bf16) and the
    rest, run every frame; ``bags``: the BEV pooling as embedding bags
    (:class:`~maptr_ros.engines.openvino_bags.Bags`; None where the graph has no BEV pooling)."""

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
        if precision in ("bf16", "bf16all") and not bf16_part:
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
        self.bags = pool_with_bags(ov_model, CALIBRATION_INPUTS)  # the BEV pooling's ScatterND
        self._bag_cells = None  # the static value that holds the bags' cells
        parts = list(split_model(ov_model, BF16_PART[precision])) if bf16_part else [ov_model]
        hints = ["bf16", "f32"] if len(parts) == 2 else ["f32"]
        self.static, self.parts = [], []  # (request, input names, {value name: compiled output})
        self._static_key, self._static_values = None, {}
        for i, (part, hint) in enumerate(zip(parts, hints)):
            static, part, static_names = split_static(part, CALIBRATION_INPUTS, f"static{i}")
            if self.bags is not None and self._bag_cells is None:
                self._bag_cells = _take_static_result(part, BAG_CELLS)
            if static is not None:  # geometry: f32 whatever the part's hint
                compiled = core.compile_model(static, "CPU", {**config, "INFERENCE_PRECISION_HINT": "f32"})
                outputs = {n: compiled.output(k) for k, n in enumerate(static_names)}
                self.static.append((compiled.create_infer_request(), _parameter_names(static), outputs))
            compiled = core.compile_model(part, "CPU", {**config, "INFERENCE_PRECISION_HINT": hint})
            if i == len(parts) - 1:
                outputs = {k: next(o for o in compiled.outputs if k in o.get_names()) for k in OUTPUT_NAMES}
            else:
                outputs = {"feats": compiled.output(0)}
            self.parts.append((compiled.create_infer_request(), _parameter_names(part), outputs))
        if self.bags is not None and self._bag_cells is None:
            raise RuntimeError(f"{path}: the BEV pooling's cells are not part of the calibration-only model")

    def _static_inputs(self, values: dict) -> dict:
        """The static models' outputs for this calibration: run again only when it changed."""
        key = tuple(values[k].tobytes() for k in CALIBRATION_INPUTS)
        if key != self._static_key:
            self._static_values = {}
            for request, names, outputs in self.static:
                result = request.infer({n: values[n] for n in names})
                self._static_values.update({k: np.array(result[o]) for k, o in outputs.items()})
            if self.bags is not None:
                self._static_values.update(self.bags.inputs(self._static_values[self._bag_cells]))
            self._static_key = key
        return self._static_values

    def __call__(self, batch):
        values = {k: np.ascontiguousarray(batch[k].detach().cpu().numpy(), np.float32) for k in INPUT_NAMES}
        values.update(self._static_inputs(values))
        for request, names, outputs in self.parts:
            # no copies: the inputs are read in place, and an output is read before its request
            # runs again (the next part reads ``feats`` at once; ``cls`` / ``pts`` are copied below)
            result = request.infer({n: values[n] for n in names}, share_inputs=True, share_outputs=True)
            values.update({k: result[o] for k, o in outputs.items()})
        cls, pts = (np.array(values[k], np.float32) for k in OUTPUT_NAMES)
        return torch.from_numpy(cls), torch.from_numpy(pts)
