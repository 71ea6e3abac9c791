"""Moved to :mod:`maptr_ros.testing.launch` (the benchmark uses it too); kept for the tests' imports."""

from maptr_ros.testing.launch import RosProcesses, lifecycle  # noqa: F401
