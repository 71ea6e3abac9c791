"""Moved to :mod:`maptr_ros.testing.frames` (the benchmark uses it too); kept for the tests' imports."""

from maptr_ros.testing.frames import BASE_STAMP_NS, frame_image, make_rig, stamp_ns  # noqa: F401
