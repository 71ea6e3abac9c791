"""The fast routes: each builds, runs and agrees with torch fp32 within its stated tolerance
(``maptr_ros.engines.check.tolerance_for``) on a real frame of the synthetic world with the
shipped tiny weights: torch ``bf16mixed`` (the decoder's point arithmetic in float32),
``torch_compile`` (inductor; eager with a one-line message where compilation fails) and OpenVINO
``int8`` (NNCF post-training quantisation, the calibration set in the IR's metadata). The route
names have one home, ``maptr_ros.engines.names``, importable without torch. Speed is not tested
here (``bench/model_latency.py``)."""

import copy
import json
import subprocess
import sys

import pytest
import torch

from maptr_ros.engines import ROUTES, EngineFileError, EngineUnavailableError, build_engine, check_route
from maptr_ros.engines.check import check_engine, compare_outputs, demo_batch, tolerance_for
from maptr_ros.engines.names import BACKENDS, PRECISIONS
from maptr_ros.engines.torch_engine import Float32, float32_parts, prepare_model
from maptr_ros.model import build_model, get_config, load_model_file
from maptr_ros.model.checkpoint import DEFAULT_MODEL_FILE


@pytest.fixture(scope="module")
def shipped():
    model, cfg, _ = load_model_file(DEFAULT_MODEL_FILE)
    return {"model": model, "cfg": cfg, "batch": demo_batch(cfg)}


def test_route_names_have_one_home_that_loads_without_torch():
    assert set(ROUTES) == set(BACKENDS)
    assert all(set(p) <= set(PRECISIONS) for p in ROUTES.values())
    assert set(PRECISIONS) == {p for ps in ROUTES.values() for p in ps}
    code = "import sys, maptr_ros.engines as e; print(e.PRECISIONS, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().endswith("False"), out
    for backend, precision, text in (
        ("nope", "fp32", "backend must be one of"),
        ("torch", "fp64", "precision must be one of"),
        ("onnxruntime", "int8", "runs fp32 only"),
        ("torch", "int8", "runs fp32/fp16/bf16/bf16all/bf16mixed only"),
    ):
        with pytest.raises(ValueError, match=text) as info:
            check_route(backend, precision)
        assert "\n" not in str(info.value)


def test_a_precision_the_backend_does_not_run_is_refused_in_one_line(shipped):
    for backend, precision in (("torch", "int8"), ("onnxruntime", "bf16mixed"), ("openvino", "bf16mixed")):
        with pytest.raises(EngineUnavailableError, match=f"backend '{backend}' runs .* only") as info:
            build_engine(backend, copy.deepcopy(shipped["model"]), shipped["cfg"], precision=precision)
        assert "\n" not in str(info.value)


def test_bf16mixed_keeps_the_point_arithmetic_in_float32(shipped):
    model = prepare_model(copy.deepcopy(shipped["model"]), torch.device("cpu"), "bf16mixed")
    names = float32_parts(shipped["model"])
    cfg = shipped["cfg"]
    assert "reference_points" in names
    assert {f"reg_branches.{i}" for i in range(cfg.num_layers)} <= set(names)
    assert {f"decoder.layers.{i}.cross_attn.sampling_offsets" for i in range(cfg.num_layers)} <= set(names)
    for name in names:
        part = model.get_submodule(name)
        assert isinstance(part, Float32), name
        assert all(p.dtype == torch.float32 for p in part.parameters()), name
        # the float32 weights are the original ones, not bf16-rounded copies
        original = dict(shipped["model"].get_submodule(name).named_parameters())
        assert all(torch.equal(p, original[k.removeprefix("inner.")]) for k, p in part.named_parameters())
    layer = model.decoder.layers[0]
    assert layer.ffn.layers[0][0].weight.dtype == torch.bfloat16
    assert layer.attn_inst.attn.in_proj_weight.dtype == torch.bfloat16
    assert layer.cross_attn.value_proj.weight.dtype == torch.bfloat16


def test_bf16mixed_agrees_with_torch_fp32_within_its_tolerance(shipped):
    s = shipped
    engine = build_engine("torch", copy.deepcopy(s["model"]), s["cfg"], precision="bf16mixed")
    comp, ok = check_engine(engine, s["model"], s["cfg"], s["batch"], "bf16mixed")
    assert ok, comp.summary()
    assert comp.confident > 0, "no confident detection on the demo frame: the tolerance would not bite"


def test_torch_compile_falls_back_to_eager_with_one_line(shipped, monkeypatch):
    s = shipped

    def broken(fn, **kwargs):
        def run(batch):
            raise RuntimeError("inductor says no\nsecond line of the traceback")

        return run

    monkeypatch.setattr(torch, "compile", broken)
    messages = []
    engine = build_engine("torch_compile", copy.deepcopy(s["model"]), s["cfg"], log=messages.append)
    out = engine(s["batch"])
    assert engine.compiled is False
    assert messages == [
        "backend 'torch_compile': compilation failed (RuntimeError: inductor says no); running eager PyTorch"
    ]
    ref = build_engine("torch", copy.deepcopy(s["model"]), s["cfg"])(s["batch"])
    assert torch.equal(out[0], ref[0]) and torch.equal(out[1], ref[1])
    engine(s["batch"])
    assert len(messages) == 1, "the message is said once"


def small_config():
    """tiny at small sizes: one decoder layer, 128 x 64 images, a coarse BEV (compiles faster)."""
    return get_config("tiny").replace(
        num_layers=1,
        input_size=(128, 64),
        voxel_size=(0.6, 0.6, 20.0),
        bev_h=50,
        bev_w=25,
        num_vec_one2one=10,
        max_num=10,
        dbound=(1.0, 35.0, 4.0),
    )


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["fp32", "bf16mixed"])
def test_torch_compile_builds_runs_and_agrees_with_torch_fp32(precision):
    from maptr_ros.engines.export import example_inputs
    from maptr_ros.engines.layout import INPUT_NAMES

    cfg = small_config()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    batch = dict(zip(INPUT_NAMES, example_inputs(cfg)))
    batch["img"] = torch.randn_like(batch["img"])
    messages = []
    engine = build_engine(
        "torch_compile", copy.deepcopy(model), cfg, precision=precision, log=messages.append
    )
    comp, ok = check_engine(engine, model, cfg, batch, precision)
    if shutil_which_cxx() is None:
        assert engine.compiled is False and messages, "no C++ compiler: the fallback must say so"
        return
    assert engine.compiled is True, messages
    assert ok, comp.summary()
    if precision == "fp32":
        assert comp.max_logit_diff < 1e-3 and comp.max_norm_point_diff < 1e-4, comp.summary()


def shutil_which_cxx():
    import shutil

    return shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")


@pytest.fixture(scope="module")
def int8(shipped, tmp_path_factory):
    """The shipped tiny weights' int8 IR, made as the node makes it: exported, then quantised
    on the default calibration set next to the export."""
    pytest.importorskip("nncf")
    from maptr_ros.engines.build import onnx_file_for

    cache = tmp_path_factory.mktemp("engine_cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("MAPTR_ENGINE_CACHE", str(cache))
    try:
        messages = []
        engine = build_engine(
            "openvino",
            copy.deepcopy(shipped["model"]),
            shipped["cfg"],
            precision="int8",
            model_file=DEFAULT_MODEL_FILE,
            log=messages.append,
        )
        onnx, _ = onnx_file_for(shipped["model"], shipped["cfg"], DEFAULT_MODEL_FILE, None)
    finally:
        mp.undo()
    return {"engine": engine, "onnx": onnx, "messages": messages, "cache": cache}


@pytest.mark.slow
def test_openvino_int8_agrees_with_torch_fp32_within_its_tolerance(shipped, int8):
    s = shipped
    engine = int8["engine"]
    assert engine.path == int8["onnx"].with_name(int8["onnx"].stem + ".int8.xml")
    assert any("quantising" in m for m in int8["messages"])
    comp, ok = check_engine(engine, s["model"], s["cfg"], s["batch"], "int8")
    assert ok, comp.summary()
    assert comp.confident > 0
    # quantised for real: int8 weights in the IR
    import openvino as ov

    types = {op.get_output_element_type(0) for op in ov.Core().read_model(str(engine.path)).get_ops()}
    assert ov.Type.i8 in types or ov.Type.u8 in types, types
    # the float image part (the depth net) runs in bf16 where the CPU has it: two compiled parts
    bf16 = "BF16" in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    assert len(engine.parts) == (2 if bf16 else 1)


@pytest.mark.slow
def test_the_int8_file_records_its_calibration_and_is_bound_to_the_weights(shipped, int8, tmp_path):
    import openvino as ov

    from maptr_ros.engines.layout import read_openvino_metadata
    from maptr_ros.engines.quantize import IGNORED_PATTERNS, Calibration, int8_file_problem

    s = shipped
    path = int8["engine"].path
    meta = read_openvino_metadata(ov.Core().read_model(str(path)))
    assert meta["maptr.precision"] == "int8"
    calib = json.loads(meta["maptr.calibration"])
    assert calib["dataset"] == "maptr_ros.data.synthetic" and calib["split"] == "train"
    assert calib["frames"] == Calibration().frames and calib["ignored"] == list(IGNORED_PATTERNS)
    sha = meta["maptr.model_sha256"]
    assert int8_file_problem(path, s["cfg"], sha) == ""
    assert "calibration" in int8_file_problem(path, s["cfg"], sha, Calibration(seed=1))
    assert "other weights" in int8_file_problem(path, s["cfg"], "0" * 64)
    # the IR as an engine file: int8 only with precision int8, and only for its own weights
    model = copy.deepcopy(s["model"])
    again = build_engine(
        "openvino", model, s["cfg"], precision="int8", model_file=DEFAULT_MODEL_FILE, engine_file=path
    )
    assert torch.equal(again(s["batch"])[0], int8["engine"](s["batch"])[0])
    with pytest.raises(EngineFileError, match="an int8 .* file; precision 'fp32'") as info:
        build_engine(
            "openvino", model, s["cfg"], precision="fp32", model_file=DEFAULT_MODEL_FILE, engine_file=path
        )
    assert "\n" not in str(info.value)
    from maptr_ros.engines.export import export_openvino

    float_ir = export_openvino(int8["onnx"], tmp_path / "float.xml")
    with pytest.raises(EngineFileError, match="a float file, not quantised; precision 'int8'"):
        build_engine(
            "openvino", model, s["cfg"], precision="int8", engine_file=float_ir, model_file=DEFAULT_MODEL_FILE
        )
    torch.manual_seed(1)
    other = build_model(s["cfg"])
    with pytest.raises(EngineFileError, match="other weights"):
        build_engine("openvino", other, s["cfg"], precision="int8", engine_file=path)


def test_pipeline_takes_the_new_routes(shipped, monkeypatch):
    from maptr_ros.pipeline import PRECISIONS as PIPELINE_PRECISIONS
    from maptr_ros.pipeline import MapPipeline

    assert PIPELINE_PRECISIONS == PRECISIONS
    s = shipped
    pipe = MapPipeline.from_model(s["model"], s["cfg"], precision="bf16mixed")
    assert pipe.precision == "bf16mixed" and pipe.backend == "torch"
    with pytest.raises(ValueError, match="precision must be one of"):
        MapPipeline.from_model(s["model"], s["cfg"], precision="int4")
    with pytest.raises(EngineUnavailableError, match="runs fp32 only"):
        MapPipeline.from_model(s["model"], s["cfg"], precision="int8", backend="onnxruntime")


def test_tolerances_are_stated_per_precision():
    assert tolerance_for("bf16mixed").confident_m < tolerance_for("int8").confident_m
    assert tolerance_for("bf16all") == tolerance_for("bf16")
    # a confident detection moved by more than the bf16mixed limit is out
    cfg = get_config("tiny")
    cls = torch.full((1, cfg.num_vec_one2one, cfg.num_classes), -5.0)
    cls[0, 0, 0] = 3.0
    pts = torch.full((1, cfg.num_vec_one2one, cfg.num_pts, 2), 0.5)
    moved = pts.clone()
    moved[0, 0, 0, 0] += 0.3 / (cfg.pc_range[3] - cfg.pc_range[0])  # 0.3 m in x
    comp = compare_outputs((cls, pts), (cls, moved), cfg, tie=0.03)
    assert comp.confident == 1 and 0.29 < comp.max_confident_point_diff_m < 0.31
    assert not comp.within(tolerance_for("bf16mixed")) and comp.within(tolerance_for("int8"))


@pytest.mark.slow
def test_gpu_check_dry_run_runs_on_the_cpu(tmp_path):
    """bench/gpu_check.py's CPU self-check (no GPU here): every step runs and passes."""
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "bench" / "gpu_check.py"
    out = tmp_path / "gpu.json"
    args = [
        sys.executable,
        str(script),
        "--dry-run",
        "--configs",
        "tiny",
        "--seconds",
        "0.5",
        "--out",
        str(out),
    ]
    run = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["dry_run"] and result["parity"]["ok"]
    assert {r["precision"] for r in result["timings"]} == {"fp32", "bf16", "bf16all", "bf16mixed"}
    assert all(v["steps_per_s"] > 0 and v["finite"] for v in result["training"].values())
