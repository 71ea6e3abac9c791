"""No committed file (code, docs, results, training records) holds an absolute path of a machine,
and results writers record paths with :func:`maptr_ros.portable_path.portable_path`."""

import re
import subprocess
from pathlib import Path

import pytest

from maptr_ros.portable_path import portable_path

REPO = Path(__file__).resolve().parents[1]
# an absolute path into a home, the root's home, a scratch or a work directory
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:home|root|tmp|work|Users)/")
BINARY = {".png", ".jpg", ".pt", ".pth", ".npz", ".npy", ".mcap", ".onnx", ".gif", ".mp4", ".db3"}


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout: the committed files are unknown")
    return [REPO / name for name in out.split("\0") if name]


def test_no_committed_file_holds_a_machine_path():
    offending = []
    for path in _tracked_files():
        if path.suffix.lower() in BINARY or path.name == Path(__file__).name or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if MACHINE_PATH.search(line):
                offending.append(f"{path.relative_to(REPO)}:{n}: {line.strip()[:120]}")
    assert not offending, "absolute machine paths committed:\n" + "\n".join(offending)


def test_the_pattern_finds_what_it_should():
    assert MACHINE_PATH.search('"model_file": "/work/main/runs/model.pt"')
    assert MACHINE_PATH.search("see /home/me/x and /tmp/y")
    assert not MACHINE_PATH.search('"model_file": "runs/tiny/model.pt", url https://x.org/home/a')


def test_portable_path_is_relative_under_the_working_directory_else_the_name(tmp_path, monkeypatch):
    (tmp_path / "runs").mkdir()
    model = tmp_path / "runs" / "model.pt"
    assert portable_path(model, tmp_path) == "runs/model.pt"
    assert portable_path("runs/model.pt", tmp_path) == "runs/model.pt"
    assert portable_path(model, tmp_path / "runs" / "other") == "model.pt"
    monkeypatch.chdir(tmp_path / "runs")
    assert portable_path(model) == "model.pt" and portable_path(str(model)) == "model.pt"
