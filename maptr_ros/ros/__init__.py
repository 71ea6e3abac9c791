"""ROS 2 shell around :mod:`maptr_ros.pipeline` (node, transforms, sync, messages, diagnostics)."""
