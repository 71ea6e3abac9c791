"""A normal Jazzy workspace: the README's recipe makes colcon find both packages, colcon run by the
venv's interpreter builds the package with that interpreter, and colcon test finds the pytest
suite through the package's ``test`` extra."""

import importlib.metadata
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _colcon(*args, cwd: Path, timeout: float = 600, env=None) -> subprocess.CompletedProcess:
    """``python -m colcon ARGS`` by this interpreter (the README's venv route: colcon run by the
    venv's Python); skipped where colcon is not installed."""
    if importlib.util.find_spec("colcon_core") is None:
        pytest.skip("colcon is not installed in this environment")
    return subprocess.run(
        [sys.executable, "-m", "colcon", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _workspace(tmp_path) -> Path:
    """``~/ws/src`` of the README: the clone (a symlink to this repository) and the one-line
    maptr_msgs symlink beside it."""
    src = tmp_path / "ws" / "src"
    src.mkdir(parents=True)
    (src / "maptr_ros").symlink_to(ROOT, target_is_directory=True)
    os.symlink("maptr_ros/msg_defs/maptr_msgs", src / "maptr_msgs")
    return src.parent


def _colcon_list(ws: Path) -> set[str]:
    colcon = shutil.which("colcon") or str(Path(sys.prefix) / "bin" / "colcon")
    if not Path(colcon).exists():
        pytest.skip("colcon is not installed in this environment")
    out = subprocess.run(
        [colcon, "list", "--names-only"], cwd=ws, capture_output=True, text=True, timeout=120, check=True
    )
    return set(out.stdout.split())


def test_readme_symlink_recipe_lets_colcon_find_the_interfaces(tmp_path):
    src = tmp_path / "ws" / "src"
    src.mkdir(parents=True)
    (src / "maptr_ros").symlink_to(ROOT, target_is_directory=True)  # = the clone
    assert _colcon_list(tmp_path / "ws") == {"maptr_ros"}  # the pitfall: msg_defs is not searched
    os.symlink("maptr_ros/msg_defs/maptr_msgs", src / "maptr_msgs")  # the README's one line
    assert _colcon_list(tmp_path / "ws") == {"maptr_ros", "maptr_msgs"}
    assert "ln -s maptr_ros/msg_defs/maptr_msgs maptr_msgs" in (ROOT / "README.md").read_text()


def test_pytest_is_the_test_extra():
    requires = importlib.metadata.distribution("maptr_ros").requires or []
    assert any(r.startswith("pytest") and 'extra == "test"' in r for r in requires), requires


def test_system_ros_route_installs_no_ros_wheels():
    lines = [ln.split("#")[0].strip() for ln in (ROOT / "requirements.txt").read_text().splitlines()]
    pkgs = [ln for ln in lines if ln]
    assert not [p for p in pkgs if p.startswith(("ros-jazzy", "setuptools", "colcon", "catkin"))], pkgs
    ros = (ROOT / "requirements-ros-pypi.txt").read_text()
    assert "ros-jazzy-rclpy" in ros and "setuptools<80" in ros


README = (ROOT / "README.md").read_text()


def _jazzy_route() -> list[str]:
    """The commands of the README's "On a normal ROS 2 Jazzy install" block."""
    section = README[README.index("## On a normal ROS 2 Jazzy install") :]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def test_readme_jazzy_route_uses_a_venv_that_sees_the_system_ros():
    """Ubuntu 24.04's Python refuses ``pip install`` (PEP 668): the route installs into a venv made
    with --system-site-packages, runs colcon by the venv's interpreter and keeps colcon out of it."""
    route = _jazzy_route()
    assert not [c for c in route if c.startswith(("pip ", "pip3 ", "sudo pip"))], route
    venv = next(c for c in route if "-m venv" in c)
    assert "--system-site-packages" in venv and "touch .venv/COLCON_IGNORE" in venv
    assert any(c.startswith(".venv/bin/pip install -r src/maptr_ros/requirements.txt") for c in route)
    assert any(c.startswith(".venv/bin/python -m colcon build") for c in route)
    assert any(c.startswith(".venv/bin/python -m colcon test") for c in route)
    # requirements.txt pins the numpy that Jazzy's message packages are built against
    assert "numpy==1.26.4" in (ROOT / "requirements.txt").read_text()


@pytest.mark.slow
def test_colcon_build_and_test_by_the_venvs_interpreter(tmp_path):
    """The README's workspace, built and tested as the Jazzy route does (``python -m colcon`` by
    the venv's interpreter), with this venv standing in for /opt/ros/jazzy: maptr_ros is built
    (maptr_msgs comes from the underlay that scripts/setup.sh built with the same CMake files, to
    keep the test short), its executables start the venv's interpreter, and ``colcon test``
    runs a subset of the suite and reports it through ``colcon test-result``."""
    ws = _workspace(tmp_path)
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix)
    build = _colcon("build", "--packages-select", "maptr_ros", cwd=ws, env=env)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    node = ws / "install" / "maptr_ros" / "lib" / "maptr_ros" / "map_node"
    assert node.read_text().splitlines()[0] == f"#!{sys.executable}"
    assert (ws / "install" / "maptr_ros" / "share" / "maptr_ros" / "config" / "map_node.yaml").is_file()
    subset = "test_chamfer_distance_hand_value or test_hand_worked_example"
    tested = _colcon("test", "--packages-select", "maptr_ros", "--pytest-args", "-k", subset, cwd=ws, env=env)
    assert tested.returncode == 0, tested.stdout[-3000:] + tested.stderr[-3000:]
    result = _colcon("test-result", "--verbose", cwd=ws, env=env)
    assert result.returncode == 0, result.stdout
    assert "2 tests, 0 errors, 0 failures, 0 skipped" in result.stdout, result.stdout
