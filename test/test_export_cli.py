"""maptr-export as installed (``ros2 run`` resolution): an ONNX export of the shipped weights that
the tool itself checks against PyTorch, usable as the node's engine; bad inputs are one line and
exit 1."""

import subprocess

import pytest

from maptr_ros.engines.layout import file_sha256, read_onnx_metadata
from maptr_ros.model.checkpoint import DEFAULT_MODEL_FILE
from maptr_ros.ros_process import resolve_executable

pytestmark = pytest.mark.slow  # an export and a check in a fresh process


def run_export(*args, timeout=300):
    argv = [str(resolve_executable("maptr_ros", "maptr-export")), *map(str, args)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def test_export_writes_a_checked_onnx_file(tmp_path):
    out = tmp_path / "tiny.onnx"
    run = run_export(DEFAULT_MODEL_FILE, out)
    assert run.returncode == 0, run.stderr[-2000:]
    assert f"wrote {out}" in run.stdout
    assert "onnxruntime vs torch fp32 on a synthetic frame: top-40: ranking same" in run.stdout
    assert "Traceback" not in run.stderr
    assert read_onnx_metadata(out)["maptr.model_sha256"] == file_sha256(DEFAULT_MODEL_FILE)


@pytest.mark.parametrize(
    "make,words",
    [
        (lambda d: (d / "missing.pt", d / "x.onnx", ()), ("missing.pt",)),
        (lambda d: ((d / "junk.pt").write_bytes(b"junk") and d / "junk.pt", d / "x.onnx", ()), ("junk.pt",)),
        (lambda d: (DEFAULT_MODEL_FILE, d / "x.xml", ()), ("x.xml", "writes a .onnx file")),
        (lambda d: (DEFAULT_MODEL_FILE, d / "x.onnx", ("--format", "openvino")), ("writes a .xml file",)),
    ],
)
def test_bad_inputs_are_one_line(tmp_path, make, words):
    model, out, extra = make(tmp_path)
    run = run_export(model, out, *extra)
    assert run.returncode == 1, (run.returncode, run.stderr[-2000:])
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("maptr-export: "), run.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()
