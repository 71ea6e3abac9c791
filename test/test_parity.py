"""Numerical parity with the official MapTRv2 forward (hustvl/MapTR, branch maptrv2, CPU, fp32).

The fixture (``official_state_dict.pth``, ``inputs.json``, ``outputs.pth``, ``images/``; its README
says how it was made) lives outside the repository: ``$MAPTR_PARITY_DIR``, else
``<repo>/../shared/reference/parity``. Without it the tests skip. With it, the official R18 weights
are converted by our importer, our ``preprocess`` runs on the fixture's PNGs with the calibration
of its ``img_metas``, the model runs once in fp32 eval with the seg heads on, and every stage is
compared with the official outputs at the tolerances of the fixture's own checker
(``check_parity.py``): preprocessing, depth net, BEV, every decoder layer and the decoded top-50.

With ``official_cells.pth`` in the fixture (its README, "CPU differences") the comparison does not
depend on the CPU: the port's BEV-pool cell of every frustum point is compared with the official
one first. They may differ only at points within ``VOXEL_NEAR`` cell of a cell boundary (float
rounding of the geometry decides those: ``inverse(K)`` differs by an ulp between CPUs), at most
``VOXEL_MAX_DIFF`` of them; only then are those points pinned to the official cell for the rest of
the forward, and the final points are held to 5e-3 m (the official code itself differs by 2.4e-3 m
between two CPUs with the point pinned). Without the file the old comparison runs (2e-3 m).
"""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import maptr_ros.model.lss as lss
from maptr_ros.geometry import lidar2img
from maptr_ros.model import build_model, decode, get_config, preprocess
from maptr_ros.model.checkpoint import load_state_strict
from maptr_ros.model.import_official import convert_state_dict, read_official
from maptr_ros.model.lss import mlp_input

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
FIXTURE_FILES = ("official_state_dict.pth", "inputs.json", "outputs.pth")
CELLS_FILE = "official_cells.pth"
VOXEL_NEAR = 1e-4  # cells: a port's cell may differ from the official one only this close to a boundary
VOXEL_MAX_DIFF = 8  # ... and at most at this many frustum points

TOLERANCE = {  # max abs difference, in the unit of each quantity (the fixture checker's values)
    "img": 1e-4,  # normalised image values at the fixture's sample positions
    "img_stat": 1e-5,  # image mean / std
    "intrinsics": 1e-3,  # K, values ~1e3
    "img_aug": 1e-6,
    "lidar2img": 1e-2,  # values up to ~1e3 (float32 products)
    "mlp_input": 1e-3,  # values up to ~1.3e3
    "depth": 1e-4,  # softmax probabilities
    "pv_seg": 1e-4,
    "bev_stat": 1e-5,  # BEV mean, std and row / column / channel means
    "bev": 1e-3,  # BEV values at the fixture's sample positions
    "bev_seg": 1e-4,
    "cls": 1e-3,  # per-layer class logits
    "pts": 1e-4,  # per-layer normalised points
    "scores": 1e-4,  # final top-50 scores
    "final_pts": 5e-3,  # final top-50 points, metres (FINAL_PTS_WITHOUT_CELLS without the cells file)
}
FINAL_PTS_WITHOUT_CELLS = 2e-3


def fixture_dir() -> Path:
    env = os.environ.get("MAPTR_PARITY_DIR")
    return Path(env) if env else REPO.parent / "shared" / "reference" / "parity"


def _tensor(x) -> torch.Tensor:
    return x if torch.is_tensor(x) else torch.as_tensor(np.asarray(x))


def _max_diff(a, b) -> float:
    a, b = _tensor(a), _tensor(b)
    assert a.shape == b.shape, (tuple(a.shape), tuple(b.shape))
    return (a.double() - b.double()).abs().max().item()


def _stat_diff(x: torch.Tensor, summary: dict) -> float:
    x = x.double()
    return max(abs(x.mean().item() - summary["mean"]), abs(x.std().item() - summary["std"]))


def port_model(fx: Path):
    """The official checkpoint (float16 values, cast to float32) through our importer into
    ``r50_nusc`` with the fixture's backbone depth -> (model in eval mode, its config)."""
    path = fx / "official_state_dict.pth"
    state = {k: v.float() if v.is_floating_point() else v for k, v in read_official(path).items()}
    meta = torch.load(str(path), map_location="cpu", weights_only=True, mmap=True).get("meta", {})
    depth = 18 if any("depth=18" in c for c in meta.get("config_changes", [])) else 50
    cfg = get_config("r50_nusc", backbone_depth=depth)
    model = build_model(cfg)
    load_state_strict(model, convert_state_dict(state, cfg, str(path)), str(path))
    return model.eval(), cfg


def port_batch(fx: Path, metas: dict, cfg, k_scale: float = 1.0) -> dict:
    """Our preprocess() on the fixture PNGs with K at 1600x900 (``cam_intrinsic``), camera2ego and
    lidar2ego of the official img_metas. ``k_scale`` != 1 miscalibrates (to show a check fails)."""
    images = []
    for name in metas["filename"]:
        im = cv2.imread(str(fx / name), cv2.IMREAD_UNCHANGED)
        assert im is not None and im.dtype == np.uint8 and im.shape == (900, 1600, 3), name
        images.append(im)
    k = np.asarray(metas["cam_intrinsic"], np.float64)[:, :3, :3].copy()
    k[:, :2] *= k_scale
    calib = {
        "intrinsics": k,
        "cam2ego": np.asarray(metas["camera2ego"], np.float64),
        "lidar2ego": np.asarray(metas["lidar2ego"], np.float64),
    }
    return preprocess([images], [calib], cfg)


def input_diffs(batch: dict, ref: dict, metas: dict) -> dict:
    """{check name: (tolerance key, max abs diff)} of the preprocessing and the camera vector."""
    img, summary = batch["img"], ref["img_summary"]
    proj = lidar2img(batch["intrinsics"], batch["cam2ego"], batch["lidar2ego"], batch["img_aug"])[0]
    k_official = np.asarray(metas["camera_intrinsics"], np.float32)[:, :3, :3]
    return {
        "image at the sample positions": (
            "img",
            _max_diff(img.flatten()[summary["sample_index"]], summary["sample_value"]),
        ),
        "image mean/std": ("img_stat", _stat_diff(img, summary)),
        "intrinsics": ("intrinsics", _max_diff(batch["intrinsics"][0], k_official)),
        "img_aug": (
            "img_aug",
            _max_diff(batch["img_aug"][0], np.asarray(metas["img_aug_matrix"], np.float32)),
        ),
        "lidar2img": ("lidar2img", _max_diff(proj, np.asarray(metas["lidar2img"], np.float64))),
        "depth-net camera vector": (
            "mlp_input",
            _max_diff(mlp_input(batch["intrinsics"], batch["cam2ego"], batch["img_aug"]), ref["mlp_input"]),
        ),
    }


def bev_diffs(out: dict, ref: dict) -> dict:
    bev, summary = out["bev"], ref["bev_summary"]
    b0 = bev[0]
    profiles = max(
        _max_diff(b0.double().mean((0, 2)), summary["row_mean"]),
        _max_diff(b0.double().mean((0, 1)), summary["col_mean"]),
        _max_diff(b0.double().mean((1, 2)), summary["channel_mean"]),
    )
    return {
        "depth probabilities": ("depth", _max_diff(out["depth_logits"].softmax(2), ref["depth"])),
        "PV seg logits": ("pv_seg", _max_diff(out["pv_seg"], ref["pv_seg"])),
        "BEV mean/std": ("bev_stat", _stat_diff(bev, summary)),
        "BEV row/column/channel means": ("bev_stat", profiles),
        "BEV at the sample positions": (
            "bev",
            _max_diff(bev.flatten()[summary["sample_index"]], summary["sample_value"]),
        ),
        "BEV seg logits": ("bev_seg", _max_diff(out["bev_seg"], ref["bev_seg"])),
    }


def layer_diffs(out: dict, ref: dict) -> dict:
    diffs = {}
    for layer in range(ref["all_cls_scores"].shape[0]):
        diffs[f"layer {layer} class logits"] = (
            "cls",
            _max_diff(out["cls"][layer], ref["all_cls_scores"][layer]),
        )
        diffs[f"layer {layer} normalised points"] = (
            "pts",
            _max_diff(out["pts"][layer], ref["all_pts_preds"][layer]),
        )
    return diffs


def top50(out: dict, cfg):
    """Our decode() of the last layer and the query index of each element (the official coder's
    ``sigmoid().view(-1).topk``: flat index = query * classes + label)."""
    pred = decode(out["cls"][-1], out["pts"][-1], cfg)[0]
    classes = out["cls"].shape[-1]
    _, flat = out["cls"][-1].sigmoid().flatten(1).topk(len(pred))
    assert np.array_equal((flat % classes)[0].numpy(), pred.labels)  # decode's order is the top-k's
    return pred, (flat // classes)[0].numpy()


def bad_rows(diffs: dict, tolerance: dict = TOLERANCE) -> list[str]:
    return [
        f"{name}: {v:.2e} > {tolerance[key]:.0e} ({v / tolerance[key]:.1f} x)"
        for name, (key, v) in diffs.items()
        if not v <= tolerance[key]
    ]


class PinnedVoxels:
    """Stands in for ``lss.voxel_indices`` during one forward: runs the port's own assignment,
    records where it differs from the official cells and, only if every difference is at a
    knife-edge point (``boundary_distance <= VOXEL_NEAR``) and there are at most
    ``VOXEL_MAX_DIFF``, returns the official cell there. Otherwise the port's own assignment is
    returned unchanged and ``ok`` is False. ``differ`` is the number of differing points."""

    def __init__(self, cells: dict):
        self.cell, self.valid = cells["cell"].long(), cells["valid"]
        self.distance = cells["boundary_distance"].float()
        self.own = lss.voxel_indices
        self.calls, self.differ, self.worst, self.ok = 0, None, None, False

    def __call__(self, points, lower, dx, nx):
        cell, valid = self.own(points, lower, dx, nx)
        assert cell.shape == self.cell.shape, (tuple(cell.shape), tuple(self.cell.shape))
        differ = (valid != self.valid) | (self.valid & (cell != self.cell))
        self.calls += 1
        self.differ = int(differ.sum())
        self.worst = float(self.distance[differ].max()) if self.differ else 0.0
        self.ok = self.differ <= VOXEL_MAX_DIFF and self.worst <= VOXEL_NEAR
        if self.ok:
            cell = torch.where(differ & self.valid, self.cell, cell)
            valid = torch.where(differ, self.valid, valid)
        return cell, valid

    def row(self) -> str | None:
        """None if the assignment passed, else why it failed."""
        if self.calls != 1:
            return f"voxel assignment: voxel_indices called {self.calls} times (expected once)"
        if not self.ok:
            return (
                f"voxel assignment: {self.differ} points differ from the official cells (at most "
                f"{VOXEL_MAX_DIFF}), the farthest {self.worst:.1e} cell from a boundary (at most {VOXEL_NEAR:.0e})"
            )
        return None


def port_forward(model, batch: dict, cells: dict | None) -> tuple:
    """(outputs as float32, the PinnedVoxels of the forward or None without the cells file)."""
    pin = PinnedVoxels(cells) if cells is not None else None
    if pin is not None:
        lss.voxel_indices = pin
    try:
        with torch.inference_mode():
            out = {k: v.float() for k, v in model(**batch, dense=True).items()}
    finally:
        if pin is not None:
            lss.voxel_indices = pin.own
    return out, pin


@pytest.fixture(scope="module")
def parity():
    fx = fixture_dir()
    absent = [f for f in FIXTURE_FILES if not (fx / f).is_file()]
    if absent:
        pytest.skip(f"no MapTRv2 parity fixture at {fx} (missing {', '.join(absent)}; set MAPTR_PARITY_DIR)")
    torch.manual_seed(0)
    model, cfg = port_model(fx)
    metas = json.loads((fx / "inputs.json").read_text())["img_metas"]
    ref = torch.load(str(fx / "outputs.pth"), map_location="cpu", weights_only=True)["outputs"]
    cells = torch.load(str(fx / CELLS_FILE), weights_only=True) if (fx / CELLS_FILE).is_file() else None
    tolerance = TOLERANCE if cells is not None else {**TOLERANCE, "final_pts": FINAL_PTS_WITHOUT_CELLS}
    batch = port_batch(fx, metas, cfg)
    out, pin = port_forward(model, batch, cells)
    pred, query = top50(out, cfg)
    return dict(
        fx=fx,
        cfg=cfg,
        model=model,
        metas=metas,
        ref=ref,
        cells=cells,
        pin=pin,
        tolerance=tolerance,
        batch=batch,
        out=out,
        pred=pred,
        query=query,
    )


def test_voxel_assignment(parity):
    """The port's BEV-pool cells are the official ones up to a few knife-edge points (which are
    then pinned for the other tests)."""
    if parity["pin"] is None:
        pytest.skip(f"no {CELLS_FILE} in the fixture (the other tests compare without pinning)")
    pin = parity["pin"]
    assert pin.row() is None, pin.row()


def test_preprocessing_and_camera_vector(parity):
    diffs = input_diffs(parity["batch"], parity["ref"], parity["metas"])
    assert not bad_rows(diffs), bad_rows(diffs)


def test_depth_pv_seg_and_bev(parity):
    diffs = bev_diffs(parity["out"], parity["ref"])
    assert not bad_rows(diffs), bad_rows(diffs)


def test_every_decoder_layer(parity):
    diffs = layer_diffs(parity["out"], parity["ref"])
    assert len(diffs) == 2 * parity["cfg"].num_layers == 12
    assert not bad_rows(diffs), bad_rows(diffs)


def test_final_top50(parity):
    final, pred = parity["ref"]["final"], parity["pred"]
    assert np.array_equal(pred.labels, final["labels"].numpy()), "top-50 labels differ"
    assert np.array_equal(parity["query"], final["query"].numpy()), "top-50 (query, label) order differs"
    diffs = {
        "final scores": ("scores", _max_diff(pred.scores, final["scores"])),
        "final points, metres": ("final_pts", _max_diff(pred.pts, final["pts"])),
    }
    assert not bad_rows(diffs, parity["tolerance"]), bad_rows(diffs, parity["tolerance"])


def test_the_comparison_catches_broken_ports(parity):
    """The same comparisons on a port broken on purpose: BEV rows upside down, K halved (with the
    cells file: its voxel assignment fails too and nothing is pinned)."""
    flipped = dict(parity["out"], bev=parity["out"]["bev"].flip(2))
    failing = {row.split(":")[0] for row in bad_rows(bev_diffs(flipped, parity["ref"]))}
    assert {"BEV row/column/channel means", "BEV at the sample positions"} <= failing
    assert "BEV mean/std" not in failing  # a flip keeps the statistics

    half_k = port_batch(parity["fx"], parity["metas"], parity["cfg"], k_scale=0.5)
    failing = {row.split(":")[0] for row in bad_rows(input_diffs(half_k, parity["ref"], parity["metas"]))}
    assert {"intrinsics", "lidar2img", "depth-net camera vector"} <= failing
    assert "image at the sample positions" not in failing
    if parity["cells"] is not None:
        out, pin = port_forward(parity["model"], half_k, parity["cells"])
        assert pin.row() is not None and pin.differ > 1000, (pin.differ, pin.row())
        failing = {row.split(":")[0] for row in bad_rows(bev_diffs(out, parity["ref"]))}
        assert {"BEV seg logits", "BEV at the sample positions"} <= failing, failing
