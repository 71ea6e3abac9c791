"""MapTRv2 in plain PyTorch (no ROS, no mmcv): configs, network, pre-processing, decoding, model files.

from maptr_ros.model import get_config, build_model, preprocess, decode
cfg = get_config("tiny")
model = build_model(cfg).eval()
out = model(**preprocess(images, calib, cfg))
preds = decode(out["cls"][-1], out["pts"][-1], cfg)
"""

from ..geometry import lidar2img
from .checkpoint import DEFAULT_MODEL_FILE, ModelFileError, load_model_file, read_model_file, save_model_file
from .config import CAM_NAMES, CLASS_NAMES, CONFIG_NAMES, ModelConfig, get_config
from .decode import Prediction, decode, denormalize_points, normalize_points
from .fuse import prepare_for_inference
from .maptrv2 import MapTRv2, build_model, group_attention_mask
from .preprocess import collate, preprocess, preprocess_sample

__all__ = [
    "CAM_NAMES",
    "CLASS_NAMES",
    "CONFIG_NAMES",
    "DEFAULT_MODEL_FILE",
    "MapTRv2",
    "ModelConfig",
    "ModelFileError",
    "Prediction",
    "build_model",
    "collate",
    "decode",
    "denormalize_points",
    "get_config",
    "group_attention_mask",
    "lidar2img",
    "load_model_file",
    "normalize_points",
    "prepare_for_inference",
    "preprocess",
    "preprocess_sample",
    "read_model_file",
    "save_model_file",
]
