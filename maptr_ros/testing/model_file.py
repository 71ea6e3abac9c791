"""A real model file with random weights (the tiny config) for node tests and the benchmark."""

from __future__ import annotations

import torch

from maptr_ros.model import build_model, get_config, save_model_file


def write_random_model(path, config: str = "tiny", seed: int = 0):
    """Build ``config`` with seeded random weights, save it to ``path``; returns (model, cfg)."""
    torch.manual_seed(seed)
    cfg = get_config(config)
    model = build_model(cfg).eval()
    save_model_file(str(path), model, cfg)
    return model, cfg
