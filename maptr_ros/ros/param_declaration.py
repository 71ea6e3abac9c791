"""The node's parameters declared on an rclpy node and read back: one descriptor per parameter
(description, type, range; ``ros2 param describe``), overrides rclpy refuses kept for configure
to report, and the declared values as a validated :class:`~.node_params.NodeParams`."""

from __future__ import annotations

import math

from .node_params import NodeParams, ros_defaults, spec


def descriptor(name: str, default):
    """A ``ParameterDescriptor`` of its own for one parameter: description, type, range.

    Dynamically typed, so that ``-p x:=1`` for a float arrives and :func:`coerce_param` decides
    (rclpy writes the value's type into the descriptor at declaration)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.parameter import Parameter

    s = spec(name)
    text = s.doc + (f" ({' | '.join(s.choices)})" if s.choices and " | " not in s.doc else "")
    kind = Parameter.Type.from_parameter_value(default)
    d = ParameterDescriptor(name=name, type=kind.value, description=text, dynamic_typing=True)
    if isinstance(default, float) and (s.lo is not None or s.hi is not None):
        d.floating_point_range = [
            FloatingPointRange(
                from_value=float(s.lo if s.lo is not None else -math.inf),
                to_value=float(s.hi if s.hi is not None else math.inf),
                step=0.0,
            )
        ]
    elif (
        isinstance(default, int) and not isinstance(default, bool) and (s.lo is not None or s.hi is not None)
    ):
        d.integer_range = [
            IntegerRange(
                from_value=int(s.lo if s.lo is not None else -(2**63)),
                to_value=int(s.hi if s.hi is not None else 2**63 - 1),
                step=1,
            )
        ]
    constraints = [f"> {s.lo}"] if s.lo_open else []
    if not s.live:
        constraints.append("read at configure: refused while configured (cleanup, set, configure)")
    d.additional_constraints = "; ".join(constraints)
    return d


def declare_params(node) -> dict:
    """Declare every parameter on ``node`` with its default and its own descriptor.

    An override that rclpy refuses at declaration (out of its range) is not fatal here: the
    parameter keeps its default and the refused value is returned ({name: value}), so that
    :func:`read_params` fails the configure transition with the reason instead of the node
    dying in its constructor."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    refused = {}
    for name, default in ros_defaults().items():
        try:
            node.declare_parameter(name, default, descriptor(name, default))
        except (InvalidParameterValueException, InvalidParameterTypeException):
            # rclpy keeps the command-line / file overrides here (no public accessor)
            override = node._parameter_overrides.get(name)
            refused[name] = override.value if override is not None else None
            node.declare_parameter(name, default, descriptor(name, default), ignore_override=True)
    return refused


def read_params(node, refused: dict | None = None, notes: list | None = None) -> NodeParams:
    """The declared parameters' current values as a validated :class:`NodeParams`
    (``refused``: values from :func:`declare_params` that rclpy did not accept; ``notes``: gets
    the deprecation warnings, see :meth:`NodeParams.from_ros_values`).

    Raises:
        ValueError: a parameter of the wrong type, out of range or an inconsistent combination.
    """
    values = {}
    for name, default in ros_defaults().items():
        value = node.get_parameter_or(name, None)
        values[name] = default if value is None or value.value is None else value.value
    values.update(refused or {})
    return NodeParams.from_ros_values(values, notes=notes)
