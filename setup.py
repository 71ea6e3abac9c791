"""ament_python package definition for maptr_ros.

Every console script lands in ``<prefix>/lib/maptr_ros/`` (see setup.cfg), which is where
``ros2 run maptr_ros <exe>`` looks for it. ``scripts/setup.sh`` also links the ``maptr-*`` tools
into the virtual environment's ``bin/`` so they are on PATH.
"""

import glob

from setuptools import find_packages, setup

PACKAGE = "maptr_ros"


def _data_files():
    files = [
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (
            f"share/{PACKAGE}/config",
            sorted(sum((glob.glob(f"config/*.{ext}") for ext in ("yaml", "xml", "rviz", "json")), [])),
        ),
        (f"share/{PACKAGE}/launch", sorted(glob.glob("launch/*.launch.py"))),
    ]
    weights = sorted(glob.glob("maptr_ros/weights/*.pt"))
    if weights:
        files.append((f"share/{PACKAGE}/weights", weights))
    return files


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench", "bench.*"]),
    package_data={PACKAGE: ["weights/*.pt", "weights/*.json"]},
    include_package_data=True,
    data_files=_data_files(),
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="maptr_ros maintainers",
    maintainer_email="maintainers@maptr-ros.invalid",
    description="MapTRv2 online vectorized HD map construction as a ROS 2 node",
    license="Apache-2.0",
    # colcon test runs pytest when the package declares it as its test extra.
    extras_require={"test": ["pytest", "pytest-timeout"]},
    entry_points={
        "console_scripts": [
            "map_node = maptr_ros.ros.map_node:main",
            "maptr-import-checkpoint = maptr_ros.tools.import_checkpoint:main",
            "maptr-eval = maptr_ros.tools.eval:main",
            "maptr-train = maptr_ros.tools.train:main",
            "maptr-eval-model = maptr_ros.tools.eval_model:main",
            "maptr-preview-world = maptr_ros.tools.preview_world:main",
            "maptr-make-demo-bag = maptr_ros.tools.make_demo_bag:main",
            "maptr-convert-nuscenes = maptr_ros.tools.convert_nuscenes:main",
            "maptr-convert-av2 = maptr_ros.tools.convert_av2:main",
            "maptr-replay = maptr_ros.tools.replay:main",
            "maptr-score-bag = maptr_ros.tools.score_bag:main",
            "maptr-draw-bag = maptr_ros.tools.draw_bag:main",
            "maptr-demo = maptr_ros.tools.demo:main",
            "maptr-export = maptr_ros.tools.export:main",
        ],
    },
)
