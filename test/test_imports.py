"""The package's import graph: every module imports on its own, no two modules import each other
(directly or through others), and every import follows the layer rules below.

The graph holds every ``import`` / ``from ... import`` anywhere in a module: at the top, inside
functions and methods, under ``if TYPE_CHECKING``. A function-level import is a dependency too;
it only runs later.
"""

import ast
import importlib
from pathlib import Path

import pytest

import maptr_ros

PACKAGE_DIR = Path(maptr_ros.__file__).resolve().parent

# The layers, lowest first (docs/DESIGN.md "Layers"): a part of the package (a sub-package or a
# top-level module) imports only its own modules and parts on LOWER rows; parts on the same row
# import nothing of each other. So data flows model -> engines -> pipeline -> ros / bag / tools.
LAYERS = (
    ("vocabulary", "geometry", "cli_errors", "portable_path", "ros_process"),  # names, frames, CLI errors
    ("elements", "calibration"),  # MapElement, the Calibration boundary type
    ("model", "tracking"),  # pure PyTorch network; association / tracker / local map
    ("eval",),  # official Chamfer AP, file formats, temporal metrics (uses tracking)
    ("data",),  # synthetic world, nuScenes / AV2 readers, GT (writes eval's files)
    ("viz",),  # BEV and camera pictures (draws data's GT)
    ("engines",),  # the network on a runtime: torch, onnxruntime, openvino, tensorrt
    ("pipeline", "lanes"),  # images + calibration -> elements; elements -> lanes
    ("ros", "train"),  # the node's pieces; the trainer and model evaluation
    ("bag",),  # bags: demo, converters, replay, score, draw
    ("demo", "testing"),  # the demo command's library; helpers for tests and benchmarks
    ("tools",),  # every command-line main
)
RANK = {part: i for i, row in enumerate(LAYERS) for part in row}

# Third-party libraries of ROS: only the parts on the rows from ``ros`` up, and ``ros_process``
# (which finds the ament index), may import them. Model code knows nothing of ROS.
ROS_LIBRARIES = (
    "rclpy",
    "rosbags",
    "mcap",
    "mcap_ros2",
    "ament_index_python",
    "launch",
    "launch_ros",
    "rosidl",
)
ROS_FREE = tuple(p for p in RANK if RANK[p] < RANK["ros"] and p != "ros_process")


def _modules() -> dict:
    """module name -> source file of every module of the package."""
    out = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = _modules()


def part_of(module: str) -> str:
    """``maptr_ros.model.config`` -> ``model``; ``maptr_ros.vocabulary`` -> ``vocabulary``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _imports(path: Path):
    """(line, imported name, package-relative level, names) of every import statement in the file,
    at any depth."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, 0, ()
        elif isinstance(node, ast.ImportFrom):
            yield node.lineno, node.module, node.level, tuple(a.name for a in node.names)


def _targets(name: str, path: Path, module, level: int, names) -> list[str]:
    """The absolute module names one import statement of module ``name`` refers to."""
    if level:
        base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        pkg = ".".join(base[: len(base) - level + 1])
        module = f"{pkg}.{module}" if module else pkg
    if not names:
        return [module]
    return [f"{module}.{n}" if f"{module}.{n}" in MODULES else module for n in names]


def import_edges() -> dict:
    """module -> {imported package module: first line importing it}."""
    graph = {}
    for name, path in MODULES.items():
        edges = {}
        for line, module, level, names in _imports(path):
            for target in _targets(name, path, module, level, names):
                if target in MODULES and target != name:
                    edges.setdefault(target, line)
        graph[name] = edges
    return graph


def import_graph() -> dict:
    """module -> set of package modules it imports (anywhere in it)."""
    return {m: set(e) for m, e in import_edges().items()}


def import_cycles(graph: dict) -> list[list[str]]:
    """Every import circle: one per strongly connected component of more than one module (or a
    module importing itself), as a path through it (first == last), sorted."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def connect(v):  # Tarjan's algorithm (the graph is small: recursion is fine)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(_cycle_in(graph, component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(out)


def _cycle_in(graph: dict, component: set) -> list[str]:
    """A shortest circle through the smallest module of a strongly connected component."""
    start = min(component)
    paths, seen = [[start]], {start}
    while paths:
        path = paths.pop(0)
        for n in sorted(graph.get(path[-1], ())):
            if n == start:
                return path + [start]
            if n in component and n not in seen:
                seen.add(n)
                paths.append(path + [n])
    raise AssertionError("not a strongly connected component")


def layer_violations(edges: dict) -> list[str]:
    """'module -> imported (line N): why' for every import against :data:`LAYERS`."""
    out = []
    for name, targets in sorted(edges.items()):
        here = part_of(name)
        if here == "maptr_ros":
            continue  # the package's own __init__
        for target, line in sorted(targets.items()):
            there = part_of(target)
            if there == here or there == "maptr_ros":
                continue
            if RANK[there] >= RANK[here]:
                out.append(
                    f"{name} -> {target} (line {line}): {here} (row {RANK[here]}) may not import "
                    f"{there} (row {RANK[there]})"
                )
    return out


def ros_library_imports() -> list[str]:
    """'module: library (line N)' for every ROS library imported by a ROS-free part."""
    out = []
    for name, path in MODULES.items():
        if part_of(name) not in ROS_FREE:
            continue
        for line, module, level, _ in _imports(path):
            top = (module or "").split(".")[0]
            if not level and (top in ROS_LIBRARIES or top.endswith("_msgs")):
                out.append(f"{name}: {module} (line {line})")
    return sorted(out)


def test_the_cycle_finder_finds_every_cycle():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []
    two = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c", "a"}}
    assert import_cycles(two) == [["a", "b", "a"], ["c", "d", "e", "c"]]
    assert import_cycles({"a": {"a"}}) == [["a", "a"]]


def test_the_graph_sees_relative_absolute_and_function_level_imports():
    graph = import_graph()
    assert "maptr_ros.bag.io" in graph["maptr_ros.bag.replay"]  # from .io import ...
    assert "maptr_ros.bag.messages" in graph["maptr_ros.bag.replay"]  # from . import messages
    assert "maptr_ros.cli_errors" in graph["maptr_ros.tools.replay"]  # from maptr_ros.cli_errors import
    # inside build_engine: from .torch_engine import TorchEngine
    assert "maptr_ros.engines.torch_engine" in graph["maptr_ros.engines.build"]
    # under `if TYPE_CHECKING:`
    assert "maptr_ros.model.config" in graph["maptr_ros.engines.build"]


def test_the_layer_rules_catch_an_upward_import():
    edges = {
        "maptr_ros.model.export": {"maptr_ros.engines.layout": 3},
        "maptr_ros.ros.x": {"maptr_ros.model": 1},
    }
    assert layer_violations(edges) == [
        "maptr_ros.model.export -> maptr_ros.engines.layout (line 3): model (row 2) may not import engines (row 6)"
    ]
    assert layer_violations({"maptr_ros.ros.a": {"maptr_ros.train.b": 9}})  # same row: neither way


def test_every_part_of_the_package_has_a_layer():
    parts = {part_of(m) for m in MODULES} - {"maptr_ros"}
    missing = sorted(parts - set(RANK))
    assert not missing, f"add these to LAYERS in {Path(__file__).name} (and docs/DESIGN.md): {missing}"


def test_no_import_cycles():
    cycles = import_cycles(import_graph())
    assert not cycles, f"{len(cycles)} import circle(s):\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_imports_follow_the_layers():
    bad = layer_violations(import_edges())
    assert not bad, f"{len(bad)} import(s) against the layers:\n" + "\n".join(bad)


def test_model_code_knows_nothing_of_ros():
    bad = ros_library_imports()
    assert not bad, "ROS libraries imported below the ros layer:\n" + "\n".join(bad)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_every_module_imports(name):
    importlib.import_module(name)
