"""Official MapTR Chamfer-distance AP (``chamfer_ap``), its JSON files (``formats``) and ``maptr-eval``."""

from .chamfer_ap import DEFAULT_THRESHOLDS, evaluate

__all__ = ["evaluate", "DEFAULT_THRESHOLDS"]
