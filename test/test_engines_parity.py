"""The exported graph on the official MapTRv2 parity fixture: ONNX Runtime and OpenVINO (fp32) run
the ported official R18 model's ONNX export and must reproduce the official top-50 (labels,
query order, scores, points) at the fixture checker's tolerances, like the PyTorch model does
(test_parity.py). Skips without the fixture."""

import copy
import json

import numpy as np
import pytest
import torch
from test_parity import FIXTURE_FILES, TOLERANCE, fixture_dir, port_batch, port_model

from maptr_ros.engines import build_engine
from maptr_ros.engines.check import TOLERANCES, compare_outputs
from maptr_ros.engines.export import export_onnx
from maptr_ros.model import decode

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    fx = fixture_dir()
    absent = [f for f in FIXTURE_FILES if not (fx / f).is_file()]
    if absent:
        pytest.skip(f"no MapTRv2 parity fixture at {fx} (missing {', '.join(absent)}; set MAPTR_PARITY_DIR)")
    model, cfg = port_model(fx)
    metas = json.loads((fx / "inputs.json").read_text())["img_metas"]
    final = torch.load(str(fx / "outputs.pth"), map_location="cpu", weights_only=True)["outputs"]["final"]
    batch = port_batch(fx, metas, cfg)
    path = export_onnx(model, cfg, tmp_path_factory.mktemp("parity_onnx") / "official_r18.onnx")
    torch_out = build_engine("torch", copy.deepcopy(model), cfg)(batch)
    return dict(model=model, cfg=cfg, batch=batch, final=final, path=path, torch_out=torch_out)


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_exported_graph_reproduces_the_official_top50(exported, backend):
    e = exported
    engine = build_engine(backend, e["model"], e["cfg"], engine_file=e["path"])
    cls, pts = engine(e["batch"])
    comp = compare_outputs(e["torch_out"], (cls, pts), e["cfg"], tie=TOLERANCES["fp32"].tie)
    assert comp.within(TOLERANCES["fp32"]), comp.summary()
    pred = decode(cls, pts, e["cfg"])[0]
    classes = cls.shape[-1]
    query = (cls.sigmoid().flatten(1).topk(len(pred)).indices // classes)[0].numpy()
    final = e["final"]
    assert np.array_equal(pred.labels, final["labels"].numpy()), "top-50 labels differ"
    assert np.array_equal(query, final["query"].numpy()), "top-50 (query, label) order differs"
    # the export tolerance (a few frustum rays change BEV cell, see engines.check.TOLERANCES);
    # OpenVINO also meets the fixture checker's own (scores 1e-4, points 2e-3 m)
    tol = TOLERANCES["fp32"] if backend == "onnxruntime" else None
    max_score = tol.score if tol else TOLERANCE["scores"]
    max_pts = tol.points_m if tol else TOLERANCE["final_pts"]
    assert np.abs(pred.scores - final["scores"].numpy()).max() <= max_score
    assert np.abs(pred.pts - final["pts"].numpy()).max() <= max_pts
