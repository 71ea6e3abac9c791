"""Helpers the tests and the benchmarks share (no pytest in here): deterministic camera frames and
rig (``frames``), a random-weight model file (``model_file``), helper ROS processes run with
``python -m`` (``camera_publisher``, ``fault_publisher``, ``driver_camera``, ``map_listener``,
``lifecycle_client``, ``param_client``; built from ``helper_node``, ``paced`` and ``rig_topics``)
and the launcher that starts them next to ``map_node`` (``launch``)."""
