"""Inference engines: the exported ONNX graph (standard ops only) run by ONNX Runtime and OpenVINO
(ONNX and IR, fp32 and the bf16 split) matches the PyTorch model on a real frame of the synthetic
world within the stated tolerances; exported files from another model are refused; MapPipeline
and the node's parameters take ``backend``; unusable backends fail with one clear line."""

import copy
import os

import numpy as np
import onnx
import pytest
import torch

from maptr_ros.engines import EngineFileError, EngineUnavailableError, build_engine
from maptr_ros.engines.build import onnx_file_for
from maptr_ros.engines.check import TOLERANCES, check_engine, compare_outputs, demo_batch
from maptr_ros.engines.export import export_onnx, export_openvino
from maptr_ros.engines.layout import INPUT_NAMES, file_sha256, input_shapes, read_onnx_metadata
from maptr_ros.model import build_model, load_model_file
from maptr_ros.model.checkpoint import DEFAULT_MODEL_FILE, save_model_file
from maptr_ros.pipeline import MapPipeline


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The shipped tiny weights exported once through the engine cache (as the node does)."""
    cache = tmp_path_factory.mktemp("engine_cache")
    old = os.environ.get("MAPTR_ENGINE_CACHE")
    os.environ["MAPTR_ENGINE_CACHE"] = str(cache)
    try:
        model, cfg, _ = load_model_file(DEFAULT_MODEL_FILE)
        path, sha = onnx_file_for(model, cfg, DEFAULT_MODEL_FILE, None)
    finally:
        if old is None:
            os.environ.pop("MAPTR_ENGINE_CACHE")
        else:
            os.environ["MAPTR_ENGINE_CACHE"] = old
    return {"model": model, "cfg": cfg, "onnx": path, "sha": sha, "cache": cache, "batch": demo_batch(cfg)}


def test_graph_uses_standard_ops_and_carries_the_model_config(exported):
    proto = onnx.load(str(exported["onnx"]))
    onnx.checker.check_model(proto)
    ops = {(n.domain, n.op_type) for n in proto.graph.node}
    assert {d for d, _ in ops} == {""}, "custom-domain ops in the graph"
    types = {t for _, t in ops}
    assert {"GridSample", "ScatterND", "Einsum"} <= types
    assert not types & {"Inverse", "ATen"}
    scatter = [n for n in proto.graph.node if n.op_type == "ScatterND"]
    assert all(any(a.name == "reduction" and a.s == b"add" for a in n.attribute) for n in scatter)
    shapes = {i.name: tuple(d.dim_value for d in i.type.tensor_type.shape.dim) for i in proto.graph.input}
    assert shapes == input_shapes(exported["cfg"])
    meta = read_onnx_metadata(exported["onnx"])
    assert meta["maptr.model_sha256"] == file_sha256(DEFAULT_MODEL_FILE) == exported["sha"]
    assert exported["onnx"].parent == exported["cache"]


@pytest.mark.parametrize("backend,precision", [("onnxruntime", "fp32"), ("openvino", "fp32")])
def test_fp32_engines_match_torch_on_a_real_frame(exported, backend, precision):
    e = exported
    engine = build_engine(backend, e["model"], e["cfg"], model_file=DEFAULT_MODEL_FILE, engine_file=e["onnx"])
    comp, ok = check_engine(engine, e["model"], e["cfg"], e["batch"], precision)
    assert ok, comp.summary()
    assert comp.max_logit_diff < 1e-3 and comp.max_norm_point_diff < 1e-4, comp.summary()


@pytest.mark.parametrize("precision", ["bf16", "bf16all"])
def test_openvino_bf16_within_the_bf16_tolerance(exported, precision):
    import openvino as ov

    e = exported
    if "BF16" not in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"):
        with pytest.raises(EngineUnavailableError, match="no bf16 support"):
            build_engine("openvino", e["model"], e["cfg"], precision=precision, engine_file=e["onnx"])
        return
    engine = build_engine(
        "openvino",
        e["model"],
        e["cfg"],
        precision=precision,
        model_file=DEFAULT_MODEL_FILE,
        engine_file=e["onnx"],
    )
    assert len(engine.parts) == 2  # the image part in bf16, the rest in f32
    comp, ok = check_engine(engine, e["model"], e["cfg"], e["batch"], precision)
    assert ok, comp.summary()
    # and it is bf16 indeed: not bit-equal to fp32
    assert comp.max_logit_diff > 1e-5


def test_openvino_ir_keeps_the_metadata_and_the_outputs(exported, tmp_path):
    e = exported
    xml = export_openvino(e["onnx"], tmp_path / "tiny.xml")
    engine = build_engine("openvino", e["model"], e["cfg"], model_file=DEFAULT_MODEL_FILE, engine_file=xml)
    comp, ok = check_engine(engine, e["model"], e["cfg"], e["batch"])
    assert ok, comp.summary()
    other = tmp_path / "other.pt"
    save_model_file(other, build_model(e["cfg"]))
    with pytest.raises(EngineFileError, match="other weights"):
        build_engine("openvino", e["model"], e["cfg"], model_file=other, engine_file=xml)


def test_openvino_runs_the_geometry_again_when_the_calibration_changes(exported):
    """The calibration-only part (the frustum's BEV cells) runs once per calibration: a moved
    camera gives that camera's outputs, and going back gives the first ones again."""
    e = exported
    engine = build_engine(
        "openvino", e["model"], e["cfg"], model_file=DEFAULT_MODEL_FILE, engine_file=e["onnx"]
    )
    # the pooling as embedding bags, their sorted points made from the calibration-only part
    assert engine.bags is not None and engine.bags.points == 6 * e["cfg"].num_depth_bins * 160
    assert {"bag_order", "bag_pixel", "bag_first"} <= {n for _, names, _ in engine.parts for n in names}
    static_inputs = {n for _, names, _ in engine.static for n in names}
    assert engine.static and static_inputs <= {"intrinsics", "cam2ego", "lidar2ego", "img_aug"}
    assert not any(set(names) & {"img", "feats"} for _, names, _ in engine.static)
    moved = {k: v.clone() for k, v in e["batch"].items()}
    moved["cam2ego"][0, :, 1, 3] += 2.0  # every camera 2 m to the left
    ref = {}
    for name, batch in (("first", e["batch"]), ("moved", moved), ("first again", e["batch"])):
        comp, ok = check_engine(engine, e["model"], e["cfg"], batch)
        assert ok, f"{name}: {comp.summary()}"
        ref[name] = engine(batch)
    np.testing.assert_array_equal(ref["first"][1].numpy(), ref["first again"][1].numpy())
    assert (ref["first"][1] - ref["moved"][1]).abs().max() > 0.01  # the move shows


def _lift_and_pool_graph(b, n, d, fh, fw, c, cells):
    """An OpenVINO graph of the exported splat: weight (B,N,D,fH,fW), ctx (B,N,fH,fW,C), cell
    (M,) -> ScatterND sum of (weight x ctx) rows into (cells, C) zeros."""
    from openvino import Model, Type
    from openvino import opset15 as ops

    m = b * n * d * fh * fw
    w = ops.parameter([b, n, d, fh, fw], Type.f32, name="w")
    x = ops.parameter([b, n, fh, fw, c], Type.f32, name="x")
    cell = ops.parameter([m], Type.i64, name="cell")
    lifted = ops.multiply(
        ops.unsqueeze(w, ops.constant(np.int64(5))), ops.unsqueeze(x, ops.constant(np.int64(2)))
    )
    rows = ops.reshape(lifted, ops.constant(np.array([m, c], np.int64)), False)
    index = ops.unsqueeze(cell, ops.constant(np.int64(1)))
    zeros = ops.constant(np.zeros((cells, c), np.float32))
    pooled = ops.scatter_nd_update(zeros, index, rows, reduction="sum")
    return Model([ops.result(pooled)], [w, x, cell], "splat")


def test_openvino_pools_the_bev_as_embedding_bags():
    """The lift-and-pool ScatterND becomes an embedding bag with the same sums, empty cells
    (the last ones too) zero; its sorted points come from the cells the graph gives; a ScatterND
    of another shape, or with cells that depend on more than the static inputs, is left alone."""
    import openvino as ov

    from maptr_ros.engines.openvino_bags import BAG_CELLS, pool_with_bags

    b, n, d, fh, fw, c, cells = 1, 2, 5, 3, 4, 8, 50
    m = b * n * d * fh * fw
    rng = np.random.default_rng(0)
    w = rng.random((b, n, d, fh, fw), dtype=np.float32)
    x = rng.standard_normal((b, n, fh, fw, c)).astype(np.float32)
    cell = rng.integers(0, cells - 10, m)  # the last 10 cells empty
    ref = np.zeros((cells, c), np.float32)
    lifted = (w[..., None] * x[:, :, None]).reshape(m, c)
    np.add.at(ref, cell, lifted)
    model = _lift_and_pool_graph(b, n, d, fh, fw, c, cells)
    assert pool_with_bags(model, ("w",)) is None  # the cells are not static here
    bags = pool_with_bags(model, ("cell",))
    assert bags is not None and bags.points == m and bags.cells == cells
    types = {op.get_type_name() for op in model.get_ops()}
    assert "EmbeddingBagOffsets" in types and "Multiply" not in types and "ScatterNDUpdate" not in types
    request = ov.Core().compile_model(model, "CPU").create_infer_request()
    out = request.infer({"w": w, "x": x, "cell": cell, **bags.inputs(cell)})
    got = next(v for k, v in out.items() if BAG_CELLS not in k.get_names())
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    assert not got[-10:].any()
    np.testing.assert_array_equal(out[BAG_CELLS], cell)
    with pytest.raises(ValueError, match="bag cells: expected 120 cells in"):
        bags.inputs(np.full(m, cells))
    other = _lift_and_pool_graph(b, n, d, fh, fw, c, cells)
    mul = next(op for op in other.get_ops() if op.get_type_name() == "Multiply")
    mul.input(0).replace_source_output(mul.input_value(1))  # ctx x ctx: not a lift
    assert pool_with_bags(other, ("cell",)) is None


def test_exported_file_of_another_model_is_refused(exported, tmp_path):
    e = exported
    cfg2 = e["cfg"].replace(num_vec_one2one=e["cfg"].num_vec_one2one // 2)
    with pytest.raises(EngineFileError, match=r"another model config \(1 fields differ: num_vec_one2one"):
        build_engine("onnxruntime", build_model(cfg2), cfg2, engine_file=e["onnx"])
    other = tmp_path / "other.pt"
    save_model_file(other, build_model(e["cfg"]))
    with pytest.raises(EngineFileError, match="exported from other weights"):
        build_engine("onnxruntime", e["model"], e["cfg"], model_file=other, engine_file=e["onnx"])
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not an onnx file" * 10)
    with pytest.raises(EngineFileError, match="junk.onnx: not a readable ONNX file"):
        build_engine("onnxruntime", e["model"], e["cfg"], engine_file=junk)
    with pytest.raises(FileNotFoundError, match="engine file not found"):
        build_engine("onnxruntime", e["model"], e["cfg"], engine_file=tmp_path / "missing.onnx")


def test_pipeline_backend_gives_the_torch_elements(exported):
    from maptr_ros.data.synthetic import SyntheticDataset

    sample = SyntheticDataset("val", num_scenes=1, frames_per_scene=1, seed=0, image_scale=0.5)[0]
    calib = {k: sample[k] for k in ("intrinsics", "cam2ego", "lidar2ego")}
    ref = MapPipeline(None, score_threshold=0.2).run(sample["images"], calib).elements
    assert ref, "the shipped weights find nothing on the demo frame"
    pipe = MapPipeline(None, score_threshold=0.2, backend="onnxruntime", engine_file=exported["onnx"])
    assert pipe.backend == "onnxruntime" and pipe.model is None
    got = pipe.run(sample["images"], calib).elements
    tol = TOLERANCES["fp32"]
    assert [e.class_id for e in got] == [e.class_id for e in ref]
    for a, b in zip(got, ref):
        assert abs(a.score - b.score) <= tol.score
        assert np.abs(a.points - b.points).max() <= tol.points_m


def test_unusable_backends_fail_with_one_line(exported):
    e = exported
    cases = [
        (dict(backend="tensorrt"), EngineUnavailableError, "needs a CUDA device"),
        (dict(backend="onnxruntime", precision="bf16all"), EngineUnavailableError, "runs fp32 only"),
        (dict(backend="nope"), ValueError, "backend must be one of"),
        (dict(backend="torch", engine_file=e["onnx"]), ValueError, "engine_file is for the others"),
    ]
    for kwargs, exc, text in cases:
        with pytest.raises(exc, match=text) as info:
            build_engine(
                model=copy.deepcopy(e["model"]),
                cfg=e["cfg"],
                engine_file=kwargs.pop("engine_file", None),
                **kwargs,
            )
        assert "\n" not in str(info.value)


def test_node_params_backend_reaches_the_pipeline(exported, monkeypatch):
    from maptr_ros.ros.assembly import build_pipeline
    from maptr_ros.ros.node_params import NodeParams

    monkeypatch.setenv("MAPTR_ENGINE_CACHE", str(exported["cache"]))
    mtime = exported["onnx"].stat().st_mtime_ns
    params = NodeParams().with_overrides(["backend:=onnxruntime"])
    pipe = build_pipeline(params)
    assert pipe.backend == "onnxruntime" and pipe.engine.path == exported["onnx"]
    assert exported["onnx"].stat().st_mtime_ns == mtime, "the cached export was rebuilt"
    with pytest.raises(EngineUnavailableError, match="backend 'tensorrt' needs a CUDA device"):
        build_pipeline(NodeParams().with_overrides(["backend:=tensorrt"]))
    with pytest.raises(ValueError, match="backend"):
        NodeParams().with_overrides(["backend:=tflite"])


def test_comparison_catches_a_wrong_engine(exported):
    e = exported
    ref = build_engine("torch", copy.deepcopy(e["model"]), e["cfg"])(e["batch"])
    cls, pts = ref[0].clone(), ref[1].clone()
    top = cls[0].sigmoid().flatten().topk(2).indices
    q0, q1 = (top // cls.shape[-1]).tolist()
    cls[0, [q0, q1]] = cls[0, [q1, q0]]  # swap the two best queries' logits
    comp = compare_outputs(ref, (cls, pts), e["cfg"])
    assert not comp.rank_ok or comp.max_score_diff > 1e-4
    pts2 = ref[1].clone()
    pts2[0, q0, 0, 0] += 0.01  # 0.3 m in x
    comp = compare_outputs(ref, (ref[0], pts2), e["cfg"])
    assert comp.rank_ok and 0.29 < comp.max_point_diff_m < 0.31
    assert not comp.within(TOLERANCES["fp32"]) and comp.within(TOLERANCES["bf16"])
    assert compare_outputs(ref, ref, e["cfg"]).within(TOLERANCES["fp32"])


def test_export_needs_no_batch_other_than_the_layout(exported, tmp_path):
    """An in-memory model (no file) exports too; its inputs are the layout's names, in order."""
    cfg = exported["cfg"]
    torch.manual_seed(0)
    model = build_model(cfg)
    path = export_onnx(model, cfg, tmp_path / "random.onnx")
    proto = onnx.load(str(path), load_external_data=False)
    assert [i.name for i in proto.graph.input] == list(INPUT_NAMES)
    assert [o.name for o in proto.graph.output] == ["cls", "pts"]
    engine = build_engine("onnxruntime", model, cfg, engine_file=path)  # checked by the weights' hash
    assert engine.path == path


def test_the_install_hints_name_packages_requirements_txt_pins():
    """The hints carry no versions (requirements.txt is their one home) and every package they name
    for a CPU backend is pinned there."""
    from pathlib import Path

    from maptr_ros.engines.build import INSTALL_HINTS

    req = (Path(__file__).resolve().parents[1] / "requirements.txt").read_text()
    pins = dict(
        line.split("#")[0].strip().split("==") for line in req.splitlines() if "==" in line.split("#")[0]
    )
    for backend in ("onnxruntime", "openvino"):
        hint = INSTALL_HINTS[backend]
        assert "==" not in hint and "requirements.txt" in hint
        named = hint.split("(")[0].split()[2:]  # "pip install a b (...)"
        assert named and all(pins.get(n) for n in named), (backend, named)


def test_a_backend_that_is_not_installed_names_what_to_install(exported, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "openvino", None)  # what Python does for a missing package
    with pytest.raises(
        EngineUnavailableError,
        match=r"backend 'openvino' is not installed .*pip install openvino onnx \(at the versions pinned in requirements.txt\)",
    ):
        build_engine("openvino", exported["model"], exported["cfg"], engine_file=exported["onnx"])


def test_openvino_refuses_unreadable_files_in_one_line(exported, tmp_path):
    e = exported
    for name in ("junk.onnx", "junk.xml"):
        junk = tmp_path / name
        junk.write_text("<not a model")
        with pytest.raises(EngineFileError, match=f"{name}: ") as info:
            build_engine("openvino", e["model"], e["cfg"], engine_file=junk)
        assert "\n" not in str(info.value)


def test_a_stale_cached_export_is_made_again(exported, tmp_path, monkeypatch):
    """A cached export written by an older maptr_ros (here: its config metadata lacks a field that
    the current config has) is exported again, not refused: the cache is ours, not the user's."""
    import json
    import shutil

    from maptr_ros.engines.layout import check_metadata

    e = exported
    monkeypatch.setenv("MAPTR_ENGINE_CACHE", str(tmp_path))
    cached = tmp_path / e["onnx"].name
    shutil.copy(e["onnx"], cached)
    proto = onnx.load(str(cached))
    for prop in proto.metadata_props:
        if prop.key == "maptr.config":
            old = json.loads(prop.value)
            old.pop("pad_square")
            prop.value = json.dumps(old, sort_keys=True)
    onnx.save(proto, str(cached))
    with pytest.raises(EngineFileError, match="pad_square"):
        check_metadata(read_onnx_metadata(cached), e["cfg"], e["sha"], cached)
    said = []
    path, sha = onnx_file_for(e["model"], e["cfg"], DEFAULT_MODEL_FILE, None, said.append)
    assert path == cached and sha == e["sha"]
    check_metadata(read_onnx_metadata(path), e["cfg"], sha, path)  # fits now
    assert len(said) == 1 and "stale" in said[0] and "pad_square" in said[0]
    said.clear()
    assert onnx_file_for(e["model"], e["cfg"], DEFAULT_MODEL_FILE, None, said.append)[0] == cached
    assert said == []  # a fitting cached export is used as it is


@pytest.mark.parametrize("tool", ["demo", "replay"])
def test_demo_and_replay_take_backend_and_precision(tool):
    """``--backend X --precision Y`` on maptr-demo / maptr-replay are the node parameters, in order
    with ``--node-param``; an unknown backend is a usage error."""
    import importlib

    from maptr_ros.ros.node_params import NodeParams

    parser = importlib.import_module(f"maptr_ros.tools.{tool}").build_parser()
    bag = [] if tool == "demo" else ["some_bag"]
    a = parser.parse_args(
        [*bag, "--node-param", "tracking:=false", "--backend", "openvino", "--precision", "bf16"]
    )
    assert a.node_params == ["tracking:=false", "backend:=openvino", "precision:=bf16"]
    p = NodeParams().with_overrides(a.node_params)
    assert (p.backend, p.precision) == ("openvino", "bf16")
    assert not hasattr(parser.parse_args(bag), "backend")
    with pytest.raises(SystemExit):
        parser.parse_args([*bag, "--backend", "tflite"])
