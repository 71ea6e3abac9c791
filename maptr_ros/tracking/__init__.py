"""Temporal consistency on top of the per-frame model (no ROS): :mod:`.association` (class-aware
Chamfer cost, gated bipartite assignment), :mod:`.smoothing` (per-point filtering on the
polyline), :mod:`.tracker` (births / deaths with hysteresis, ego motion, field of view) and
:mod:`.local_map` (confirmed tracks accumulated in a fixed frame)."""
