"""Invalid lifecycle transition ids refused instead of killing the node (an rclpy bug worked around).

rclpy 7.1.6 (Jazzy): a ``<node>/change_state`` request with a transition id that is not valid in
the current state (activate before configure, deactivate twice, cleanup while active; what
launch's and nav2's lifecycle managers send, by id) lets ``RCLError`` ("Transition is not
registered") escape from ``trigger_transition_by_id`` in the service callback and out of
``executor.spin()``: the node died with code 1. Requests by label were answered ``success=false``.
Upstream: ros2/rclpy issue 1209, fixed by ros2/rclpy pull request 1319 (rejects the transition in
the lifecycle node itself); this module does the same from outside for the rclpy that ships here.
"""

from __future__ import annotations


def guard_change_state(node) -> None:
    """Wrap ``node``'s (an ``rclpy.lifecycle.Node``) change_state service callback: a transition id
    without a label that is not available in the current state is answered ``success=false`` and
    logged (the valid ids listed); an ``RCLError`` of the transition itself likewise. The node
    keeps its state and runs on."""
    from rclpy.impl.implementation_singleton import rclpy_implementation

    service = node._service_change_state  # rclpy keeps the service here (no public accessor)
    handle = service.callback

    def change_state(request, response):
        t = request.transition
        machine = node._state_machine
        current = machine.current_state[1]
        valid = {tid: label for tid, label, *_ in machine.available_transitions}
        if not t.label and t.id not in valid:
            node.get_logger().warning(
                f"refused lifecycle transition id {t.id} in state '{current}' (valid: "
                + ", ".join(f"{i} {label}" for i, label in sorted(valid.items()))
                + ")"
            )
            response.success = False
            return response
        try:
            return handle(request, response)
        except rclpy_implementation.RCLError as exc:
            node.get_logger().warning(f"refused lifecycle transition in state '{current}': {exc}")
            response.success = False
            return response

    service.callback = change_state
