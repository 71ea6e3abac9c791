"""Small helpers on OpenVINO graphs, shared by the engine and its graph rewrites."""

from __future__ import annotations


def upstream_parameters(outputs) -> list:
    """The Parameter nodes the given node outputs depend on (graph order)."""
    seen, todo, params = set(), [o.get_node() for o in outputs], []
    while todo:
        node = todo.pop()
        if node.get_name() in seen:  # unique names: the Python wrappers are not
            continue
        seen.add(node.get_name())
        if node.get_type_name() == "Parameter":
            params.append(node)
        todo += [i.get_source_output().get_node() for i in node.inputs()]
    return params
