"""Paths as results record them: never an absolute path of the machine a tool ran on.

A results file (metrics JSON, score report, training record) names its inputs so that a reader
can find them again; an absolute path (into a home or scratch folder) only says where the file was on one
machine. :func:`portable_path` gives the path relative to the working directory when the file
lies under it (the repository root, for the commands of the README), else the file name alone.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath


def portable_path(path, start=None) -> str:
    """``path`` relative to ``start`` (default: the working directory) with ``/`` separators when
    it lies under ``start``, else its file name; a relative path under ``start`` stays as it is."""
    start = Path(start if start is not None else os.getcwd()).resolve()
    full = Path(start, path).resolve() if not os.path.isabs(path) else Path(path).resolve()
    try:
        return str(PurePosixPath(*full.relative_to(start).parts)) or "."
    except ValueError:
        return full.name
