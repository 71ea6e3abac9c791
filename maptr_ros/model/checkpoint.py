"""The model file: weights + the full ModelConfig + free-form metadata, versioned.

Layout (a ``torch.save`` dict, loadable with ``weights_only=True``)::

    {"format": "maptr_ros.model", "version": 1, "config_version": CONFIG_VERSION,
     "config": ModelConfig.to_dict(), "state_dict": {...}, "meta": {...}}

``version`` is the layout of this dict; ``config_version`` the key set of ``config`` (see
``config.CONFIG_VERSION``; files written before it was stored hold config version 1). A file with
an older config version is upgraded in memory when it is read; the file itself is not rewritten.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import torch

from .config import CONFIG_VERSION, ModelConfig
from .maptrv2 import MapTRv2, build_model

FORMAT = "maptr_ros.model"
VERSION = 1
DEFAULT_MODEL_FILE = Path(__file__).resolve().parent.parent / "weights" / "tiny_synthetic.pt"
"""The shipped default weights (the ``tiny`` config trained on the synthetic world)."""


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and the problem."""


def disallowed_global(exc: BaseException) -> str | None:
    """The Python object a ``torch.load(..., weights_only=True)`` refused to build, when that is
    why it failed (a genuine pickle whose metadata holds arbitrary objects); None for every other
    failure (random bytes, a truncated file, a plain pickle, ...)."""
    if not isinstance(exc, pickle.UnpicklingError):
        return None
    m = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
    return m[1] if m else None


def load_error_summary(exc: BaseException) -> str:
    """One line on why ``torch.load`` failed (torch's own messages run over many lines)."""
    text = str(exc)
    if "WeightsUnpickler error:" in text:
        text = text.split("WeightsUnpickler error:", 1)[1].split("Check the documentation", 1)[0]
    text = " ".join(text.split())[:200] or "empty or truncated file"
    return f"{type(exc).__name__}: {text}"


def save_model_file(path, model: MapTRv2, cfg: ModelConfig | None = None, meta: dict | None = None) -> Path:
    """Write ``model``'s weights with its config (``cfg`` defaults to ``model.cfg``)."""
    cfg = cfg or model.cfg
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    torch.save(
        {
            "format": FORMAT,
            "version": VERSION,
            "config_version": CONFIG_VERSION,
            "config": cfg.to_dict(),
            "state_dict": state,
            "meta": dict(meta or {}),
        },
        str(path),
    )
    return path


def read_model_file(path, map_location="cpu") -> dict:
    """The checked raw dict of a model file (format and version verified)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    try:
        blob = torch.load(str(path), map_location=map_location, weights_only=True)
    except Exception as e:
        raise ModelFileError(f"{path}: not a readable model file ({load_error_summary(e)})") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ModelFileError(
            f"{path}: not a maptr_ros model file (no format '{FORMAT}'); "
            "official checkpoints must be converted with maptr-import-checkpoint"
        )
    if blob.get("version") != VERSION:
        raise ModelFileError(
            f"{path}: model file version {blob.get('version')}, this maptr_ros reads version {VERSION}"
        )
    for key in ("config", "state_dict"):
        if not isinstance(blob.get(key), dict):
            raise ModelFileError(f"{path}: '{key}' missing or not a dict")
    blob.setdefault("config_version", 1)  # written before the config version was stored
    return blob


def load_state_strict(model: torch.nn.Module, state: dict, source: str) -> None:
    """``load_state_dict(strict=True)`` with shape checks; errors name ``source`` and the keys."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [
        f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in own
        if k in state and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or shapes:
        parts = []
        for name, items in (("missing", missing), ("unexpected", unexpected), ("mis-shaped", shapes)):
            if items:
                parts.append(
                    f"{len(items)} {name} ({', '.join(items[:8])}{', ...' if len(items) > 8 else ''})"
                )
        raise ModelFileError(f"{source}: weights do not fit the model: " + "; ".join(parts))
    model.load_state_dict(state, strict=True)


def load_model_file(path, map_location="cpu") -> tuple[MapTRv2, ModelConfig, dict]:
    """-> (model in eval mode, its config, meta)."""
    blob = read_model_file(path, map_location)
    try:
        cfg = ModelConfig.from_dict(blob["config"], source=str(path), version=blob["config_version"])
    except (TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: bad model config: {e}") from e
    model = build_model(cfg)
    load_state_strict(model, blob["state_dict"], str(path))
    model.to(map_location if isinstance(map_location, (str, torch.device)) else "cpu")
    return model.eval(), cfg, dict(blob.get("meta") or {})
