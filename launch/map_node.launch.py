"""Launch ``map_node`` (a managed lifecycle node) with a params file, namespace, model file, remaps
and autostart.

    ros2 launch maptr_ros map_node.launch.py namespace:=/perception \\
        params_file:=/path/to/map_node.yaml model_file:=/path/to/model.pt autostart:=true \\
        remaps:="cam_front/image_raw/compressed:=/sensing/front/image_raw/compressed"

``remaps`` is a ``;``-separated list of ``FROM:=TO`` topic remappings, FROM as the node names it
(its topics are relative, e.g. ``cam_front/image_raw/compressed``, so they follow the namespace).
A ``params_file`` that is not a file stops the launch with an error (exit code 1) instead of
running the node on its defaults. ``autostart`` and ``model_file`` override the params file only
when given; with ``autostart:=false`` (or ``autostart: false`` in the params file) the node waits
in ``unconfigured`` for a lifecycle manager (``ros2 lifecycle set <node> configure``; nav2's
lifecycle manager needs ``bond_timeout: 0.0``).
``launch`` and ``launch_ros`` come with a ROS 2 install (they are not on PyPI), so they are imported
inside :func:`generate_launch_description` only.
"""

PACKAGE = "maptr_ros"
EXECUTABLE = "map_node"
DEFAULT_PARAMS = ("config", "map_node.yaml")  # under the package's share directory


def parse_remaps(text: str) -> list[tuple[str, str]]:
    """``"a:=b;c:=d"`` -> ``[("a", "b"), ("c", "d")]``; raises ValueError for an item without ``:=``."""
    out = []
    for item in (part.strip() for part in text.split(";")):
        if not item:
            continue
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ValueError(f"remap '{item}' must look like FROM:=TO")
        out.append((src, dst))
    return out


def check_params_file(path: str) -> str:
    """``path`` when it is a file; raises ValueError saying so (launch then exits with code 1)."""
    import os

    if not os.path.isfile(path):
        raise ValueError(f"params_file '{path}' is not a file (give a ROS parameter YAML)")
    return path


def _as_bool(text: str) -> bool:
    value = text.strip().lower()
    if value not in ("true", "false"):
        raise ValueError(f"autostart must be true or false, got '{text}'")
    return value == "true"


def generate_launch_description():
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import LifecycleNode

    share = get_package_share_directory(PACKAGE)

    def make_node(context):
        def arg(name):
            return LaunchConfiguration(name).perform(context)

        overrides = {"autostart": _as_bool(arg("autostart"))} if arg("autostart") else {}
        if arg("model_file"):
            overrides["model_file"] = arg("model_file")
        return [
            LifecycleNode(
                package=PACKAGE,
                executable=EXECUTABLE,
                name=arg("node_name"),
                namespace=arg("namespace"),
                output="screen",
                parameters=[check_params_file(arg("params_file")), overrides],
                remappings=parse_remaps(arg("remaps")),
            )
        ]

    return LaunchDescription(
        [
            DeclareLaunchArgument("namespace", default_value="", description="namespace of the node"),
            DeclareLaunchArgument("node_name", default_value=EXECUTABLE, description="node name"),
            DeclareLaunchArgument(
                "params_file",
                default_value=os.path.join(share, *DEFAULT_PARAMS),
                description="ROS parameter YAML of the node",
            ),
            DeclareLaunchArgument(
                "model_file", default_value="", description="model file ('' = the params file's / shipped)"
            ),
            DeclareLaunchArgument(
                "autostart",
                default_value="",
                description="configure and activate at start: true | false ('' = the params file's, else true)",
            ),
            DeclareLaunchArgument("remaps", default_value="", description="'FROM:=TO;FROM2:=TO2' remaps"),
            OpaqueFunction(function=make_node),
        ]
    )
