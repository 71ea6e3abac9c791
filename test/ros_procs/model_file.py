"""Moved to :mod:`maptr_ros.testing.model_file` (the benchmark uses it too); kept for the tests' imports."""

from maptr_ros.testing.model_file import write_random_model  # noqa: F401
