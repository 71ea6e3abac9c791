"""A normal Jazzy workspace: the README's recipe makes colcon find both packages, and colcon test
finds the pytest suite through the package's ``test`` extra."""

import importlib.metadata
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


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
