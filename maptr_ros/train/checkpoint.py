"""The training checkpoint (``<out>/last.pt``): what it holds, writing it atomically, reading it
back safely, and the RNG states it carries.

A checkpoint is a dict: ``format`` (:data:`CHECKPOINT_FORMAT`), ``version``
(:data:`CHECKPOINT_VERSION`), ``model`` (state dict), ``optimizer`` (state dict), ``state`` (the
loop's ``iter``, ``epoch``, ``iter_in_epoch``, ``wall`` seconds), ``train_config``
(``TrainConfig.to_dict()``), ``config_version`` and ``model_config`` (the model config dict),
``rng`` (:func:`rng_state`). It is not a model file (``maptr_ros.model.checkpoint``): ``maptr-train
--export`` writes that.
"""

from __future__ import annotations

import os
import random

import numpy as np
import torch

from ..model.checkpoint import ModelFileError, disallowed_global, load_error_summary
from ..model.config import CONFIG_VERSION, upgrade_config_dict

CHECKPOINT_FORMAT = "maptr_ros.train_checkpoint"
CHECKPOINT_VERSION = 2
"""Version 2: every entry loads with ``torch.load(..., weights_only=True)`` (tensors, lists and
dicts of plain values; the RNG states converted). Version 1 pickled numpy's RNG state as numpy
objects, which only a full unpickling (that can run code) reads; such files are refused."""

REQUIRED = ("model", "optimizer", "state", "model_config", "rng")
"""Entries every checkpoint has as dicts."""


def rng_state() -> dict:
    """The torch, numpy and Python global RNG states as tensors and plain values."""
    kind, keys, pos, has_gauss, cached_gaussian = np.random.get_state()
    py_version, py_state, py_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": str(kind),
            "keys": torch.from_numpy(np.asarray(keys, np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached_gaussian),
        },
        "python": {"version": int(py_version), "state": list(py_state), "gauss_next": py_gauss},
    }


def set_rng_state(state: dict) -> None:
    """Restore what :func:`rng_state` returned."""
    torch.set_rng_state(state["torch"].cpu())
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].cpu().numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"])
    )
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))


def write_checkpoint(
    path: str, model, optimizer, state: dict, train_config: dict, model_config: dict
) -> None:
    """Write a checkpoint of ``model``, ``optimizer``, the loop ``state`` and the global RNG
    states to ``path`` atomically (a ``.tmp`` file renamed over it: a crash never leaves half a
    file)."""
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "state": state,
        "train_config": train_config,
        "config_version": CONFIG_VERSION,
        "model_config": model_config,
        "rng": rng_state(),
    }
    tmp = path + ".tmp"
    torch.save(ckpt, tmp)
    os.replace(tmp, path)


def read_checkpoint(path: str, map_location="cpu") -> dict:
    """A training checkpoint, loaded with ``weights_only=True``: a file that needs full
    unpickling (pickled Python objects, e.g. planted or from an old maptr_ros) is refused. The
    model config comes back upgraded to this version's fields. Raises ModelFileError naming the
    file."""
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:
        obj = disallowed_global(e)
        if obj is not None:
            raise ModelFileError(
                f"{path}: refusing a training checkpoint that holds the Python object {obj} (loading it "
                "could run code; checkpoints of maptr_ros before checkpoint version 2 hold numpy "
                "objects): start over with --resume never or another --out"
            ) from e
        raise ModelFileError(f"{path}: not a readable training checkpoint ({load_error_summary(e)})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ModelFileError(f"{path}: not a maptr-train checkpoint (no format '{CHECKPOINT_FORMAT}')")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise ModelFileError(
            f"{path}: training checkpoint version {ckpt.get('version')}, this maptr_ros reads "
            f"version {CHECKPOINT_VERSION}"
        )
    for key in REQUIRED:
        if not isinstance(ckpt.get(key), dict):
            raise ModelFileError(f"{path}: training checkpoint has no '{key}' dict")
    try:
        ckpt["model_config"] = upgrade_config_dict(ckpt["model_config"], ckpt.get("config_version", 1), path)
    except ValueError as e:
        raise ModelFileError(str(e)) from None
    return ckpt


def restore_checkpoint(model, optimizer, ckpt: dict) -> dict:
    """Load a read checkpoint's weights, optimizer and RNG states; -> its loop state."""
    model.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    set_rng_state(ckpt["rng"])
    return ckpt["state"]
