"""The deployment kit: launch file, RViz2 config and Foxglove layout.

``launch`` / ``launch_ros`` / ``rviz2`` are not on PyPI; a real ``ros2 launch`` runs in
``test/test_ros2cli.py`` where the tools are installed. These tests check what needs none of them:
the launch file imports ROS launch modules only inside its function, names the installed
executable, its own helpers work (remaps, the params file check), and every file it or the configs
reference is installed into the package's share directory.
"""

import ast
import importlib.metadata
import importlib.util
import json
from pathlib import Path

import pytest
import yaml

from maptr_ros.vocabulary import ROS_CAMERA_NAMES

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / "launch" / "map_node.launch.py"


def _launch_module():
    spec = importlib.util.spec_from_file_location("map_node_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _share() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("maptr_ros"))


def test_launch_imports_ros_launch_only_inside_its_function():
    tree = ast.parse(LAUNCH.read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = [a.name for n in top for a in n.names] + [n.module for n in top if isinstance(n, ast.ImportFrom)]
    assert not [n for n in names if n and n.split(".")[0] in ("launch", "launch_ros", "rclpy")]
    func = next(
        n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
    )
    inner = {n.module for n in ast.walk(func) if isinstance(n, ast.ImportFrom)}
    assert {"launch", "launch_ros.actions", "launch.actions"} <= inner


def test_launch_names_the_installed_executable():
    mod = _launch_module()
    scripts = {ep.name for ep in importlib.metadata.distribution("maptr_ros").entry_points}
    assert mod.PACKAGE == "maptr_ros" and mod.EXECUTABLE in scripts


def test_launch_remap_parsing():
    mod = _launch_module()
    assert mod.parse_remaps("") == []
    assert mod.parse_remaps("/a:=/b; /c/d:=e ;") == [("/a", "/b"), ("/c/d", "e")]
    with pytest.raises(ValueError, match="FROM:=TO"):
        mod.parse_remaps("/a=/b")


def test_launch_params_file_check(tmp_path):
    mod = _launch_module()
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters: {}\n")
    assert mod.check_params_file(str(path)) == str(path)
    with pytest.raises(ValueError, match=r"params_file '.*nope.yaml' is not a file"):
        mod.check_params_file(str(tmp_path / "nope.yaml"))
    with pytest.raises(ValueError, match="is not a file"):
        mod.check_params_file(str(tmp_path))  # a folder


def test_launch_and_configs_are_installed():
    share = _share()
    mod = _launch_module()
    assert (share / "launch" / LAUNCH.name).is_file()
    assert (share.joinpath(*mod.DEFAULT_PARAMS)).is_file()
    for name in ("map_node.rviz", "foxglove_layout.json"):
        assert (share / "config" / name).is_file(), name


def test_viewer_configs_show_markers_elements_and_cameras():
    rviz = yaml.safe_load((ROOT / "config" / "map_node.rviz").read_text())
    displays = rviz["Visualization Manager"]["Displays"]
    topics = {d["Topic"]["Value"] for d in displays if "Topic" in d}
    assert "/map/markers" in topics
    assert {f"/{c}/image_raw" for c in ROS_CAMERA_NAMES} <= topics
    fox = json.loads((ROOT / "config" / "foxglove_layout.json").read_text())
    text = json.dumps(fox["configById"])
    assert "/map/markers" in text and "/map/elements" in text
    for c in ROS_CAMERA_NAMES:
        assert f"/{c}/image_raw/compressed" in text
