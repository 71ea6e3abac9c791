"""Images + calibration in, map elements out: the whole inference path without ROS.

The node, the replay tool and the tests call :class:`MapPipeline`; it wraps
``maptr_ros.model``'s ``preprocess`` -> model -> ``decode`` and adds per-class score thresholds,
a finiteness check on the network outputs and per-stage timings.

>>> pipe = MapPipeline("model.pt", score_threshold={"divider": 0.4, "boundary": 0.3})
>>> result = pipe.run(images, dict(intrinsics=K, cam2ego=C2E, lidar2ego=L2E))
>>> [(e.class_name, e.score, e.points.shape) for e in result.elements]   # points (20, 3), lidar frame
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from .calibration import Calibration
from .elements import MapElement, elements_from_prediction
from .engines.build import build_engine
from .engines.names import BACKENDS, PRECISIONS
from .model.preprocess import ImageBuffers
from .vocabulary import DEFAULT_SCORE_THRESHOLD

__all__ = ["BACKENDS", "PRECISIONS", "MapPipeline", "MapResult", "NonFiniteOutputError", "resolve_thresholds"]


class NonFiniteOutputError(RuntimeError):
    """The network produced NaN or inf (bad weights, bad calibration or a numeric overflow)."""


@dataclass
class MapResult:
    """Output of :meth:`MapPipeline.run`: elements (:class:`~maptr_ros.elements.MapElement`, lidar
    frame) and seconds per stage (``preprocess``, ``model``, ``decode``, ``total``)."""

    elements: list[MapElement]
    timings: dict = field(default_factory=dict)


def resolve_thresholds(score_threshold, class_names) -> np.ndarray:
    """One float or {class name or id: threshold} -> (C,) thresholds (classes a dict does not name:
    its ``"default"`` entry, else :data:`~maptr_ros.vocabulary.DEFAULT_SCORE_THRESHOLD`)."""
    names = list(class_names)
    if isinstance(score_threshold, dict):
        default = float(score_threshold.get("default", DEFAULT_SCORE_THRESHOLD))
        out = np.full(len(names), default, dtype=np.float32)
        for key, value in score_threshold.items():
            if key == "default":
                continue
            idx = key if isinstance(key, int) else (names.index(key) if key in names else None)
            if idx is None or not 0 <= idx < len(names):
                raise ValueError(f"score threshold for unknown class {key!r} (classes: {names})")
            out[idx] = float(value)
    else:
        out = np.full(len(names), float(score_threshold), dtype=np.float32)
    if np.any(out < 0) or np.any(out > 1) or not np.all(np.isfinite(out)):
        raise ValueError(f"score thresholds must lie in [0, 1], got {out.tolist()}")
    return out


def _count_nonfinite(t: torch.Tensor) -> int:
    """NaN / inf entries of an output (counted in numpy on the CPU: microseconds, not tens)."""
    if t.device.type != "cpu":
        return int((~torch.isfinite(t)).sum())
    a = t.detach().float().numpy()
    return int(a.size - np.count_nonzero(np.isfinite(a)))


def _check_images(images, num_cams: int) -> None:
    if len(images) != num_cams:
        raise ValueError(f"expected {num_cams} camera images, got {len(images)}")
    for i, img in enumerate(images):
        if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            desc = f"{img.dtype} {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
            raise ValueError(f"image {i} must be uint8 BGR (H, W, 3), got {desc}")


class MapPipeline:
    """MapTRv2 inference on one synchronised set of camera images.

    Args:
        model_file: a model file written by ``save_model_file`` (None = the shipped weights
            ``maptr_ros.model.checkpoint.DEFAULT_MODEL_FILE``).
        device: ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
        precision: ``"fp32"``, ``"fp16"`` (CUDA only), ``"bf16"``, ``"bf16all"``, ``"bf16mixed"``
            (autocast) or ``"int8"`` (backend ``openvino``): :mod:`maptr_ros.engines.names`; with
            backend ``openvino`` bf16 / bf16all = its bf16 hint.
        backend: ``torch`` (default), ``torch_compile``, ``onnxruntime``, ``openvino`` or
            ``tensorrt`` (see :mod:`maptr_ros.engines`): what runs the network; the last three run
            the model file's exported graph (cached per model file, exported on first use, or
            ``engine_file``).
        engine_file: an exported ``.onnx`` / OpenVINO ``.xml`` of this model file (None = cache).

    The model is prepared for inference once (BatchNorm folded, channels-last convolutions, matrix
    weights stored in the autocast dtype).
        score_threshold: one threshold for every class or {class name: threshold}.
        max_elements: top-k before thresholding (None = the config's ``max_num``).
    """

    def __init__(
        self,
        model_file=None,
        device: str = "cpu",
        precision: str = "fp32",
        score_threshold=DEFAULT_SCORE_THRESHOLD,
        max_elements: int | None = None,
        backend: str = "torch",
        engine_file=None,
    ):
        from maptr_ros.model.checkpoint import DEFAULT_MODEL_FILE, load_model_file

        path = Path(model_file) if model_file else Path(DEFAULT_MODEL_FILE)
        if not path.is_file():
            hint = " (the shipped default weights are missing; pass a model file)" if not model_file else ""
            raise FileNotFoundError(f"model file not found: {path}{hint}")
        model, cfg, meta = load_model_file(str(path), map_location="cpu")
        self._setup(cfg, meta or {}, path.stem, device, precision, score_threshold, max_elements)
        self._build_engine(model, backend, path, engine_file)

    @classmethod
    def from_model(
        cls,
        model,
        cfg,
        device: str = "cpu",
        precision: str = "fp32",
        score_threshold=DEFAULT_SCORE_THRESHOLD,
        max_elements: int | None = None,
        name: str = "",
        meta: dict | None = None,
        backend: str = "torch",
        engine_file=None,
    ) -> MapPipeline:
        """A pipeline around a copy of an in-memory model (benchmarks, training-time evaluation);
        ``model`` itself is left as it is."""
        self = cls.__new__(cls)
        self._setup(
            cfg,
            meta or {},
            name or cfg.name,
            device,
            precision,
            score_threshold,
            max_elements,
        )
        self._build_engine(copy.deepcopy(model), backend, None, engine_file)
        return self

    def _setup(self, cfg, meta, name, device, precision, score_threshold, max_elements):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise RuntimeError(f"device '{device}' requested but CUDA is not available")
        if precision == "fp16" and self.device.type != "cuda":
            raise ValueError("precision fp16 needs a CUDA device; use fp32 or bf16 on the CPU")
        self.precision = precision
        self.cfg = cfg
        self.meta = meta
        self.model_name = name
        self.class_names = tuple(cfg.class_names)
        self.thresholds = resolve_thresholds(score_threshold, self.class_names)
        self.max_elements = max_elements
        self._buffers = ImageBuffers()  # the image arrays, reused frame to frame

    def _build_engine(self, model, backend, model_file, engine_file) -> None:
        """The engine that runs the network (:func:`maptr_ros.engines.build_engine`); ``model``
        the torch backend's model (prepared in place) or the one to export."""
        self.backend = backend
        self.engine = build_engine(
            backend,
            model,
            self.cfg,
            self.device,
            self.precision,
            model_file=model_file,
            engine_file=engine_file,
        )
        self.model = getattr(self.engine, "model", None)  # the prepared torch model (backend torch)

    def set_thresholds(self, score_threshold) -> None:
        """Replace the score thresholds (one float or {class name: threshold, "default": thr})."""
        self.thresholds = resolve_thresholds(score_threshold, self.class_names)

    @property
    def num_cams(self) -> int:
        return self.cfg.num_cams

    def _sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def run(self, images, calib: Calibration | dict) -> MapResult:
        """One frame set -> elements in the lidar frame.

        Args:
            images: list (N) of uint8 BGR (H, W, 3), camera order of the model config.
            calib: a :class:`~maptr_ros.calibration.Calibration` (or a dict of its fields:
                intrinsics (N, 3, 3) for the images as given, cam2ego (N, 4, 4), lidar2ego (4, 4)).

        Raises:
            ValueError: malformed images or calibration (implausible intrinsics included).
            NonFiniteOutputError: the network output contains NaN or inf.
        """
        from maptr_ros.model import collate, decode, preprocess_sample

        _check_images(images, self.num_cams)
        calib = Calibration.of(calib, self.num_cams)
        calib.check_image_sizes([img.shape[:2] for img in images])
        timings = {}
        t0 = time.perf_counter()
        sample = preprocess_sample(list(images), calib.as_dict(), self.cfg, "frame", self._buffers)
        batch = collate([sample], self.device)
        self._sync()
        t1 = time.perf_counter()
        timings["preprocess"] = t1 - t0
        cls_scores, pts = self.engine(batch)
        self._sync()
        t2 = time.perf_counter()
        timings["model"] = t2 - t1
        bad_cls, bad_pts = _count_nonfinite(cls_scores), _count_nonfinite(pts)
        if bad_cls or bad_pts:
            raise NonFiniteOutputError(
                f"model '{self.model_name}' produced NaN/inf outputs "
                f"({bad_cls} class logits, {bad_pts} point coordinates)"
            )
        pred = decode(cls_scores, pts, self.cfg, max_num=self.max_elements)[0]
        elements = self._to_elements(pred)
        t3 = time.perf_counter()
        timings["decode"] = t3 - t2
        timings["total"] = t3 - t0
        return MapResult(elements, timings)

    def _to_elements(self, pred) -> list[MapElement]:
        """Decoded prediction -> the elements above their class's threshold, in decode order."""
        keep = np.asarray(pred.scores, np.float64) >= self.thresholds[np.asarray(pred.labels)]
        kept = replace(pred, labels=pred.labels[keep], scores=pred.scores[keep], pts=pred.pts[keep])
        return elements_from_prediction(kept, self.class_names)
