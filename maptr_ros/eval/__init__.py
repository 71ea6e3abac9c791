"""Official MapTR Chamfer-distance AP (``chamfer_ap``), its JSON files (``formats``), its table
and metrics JSON (``cli``: what ``maptr-eval`` prints), temporal metrics (``temporal``)."""

from .chamfer_ap import DEFAULT_THRESHOLDS, evaluate

__all__ = ["evaluate", "DEFAULT_THRESHOLDS"]
