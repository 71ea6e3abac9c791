"""Data: the camera rig, the synthetic world, nuScenes ground truth and the dense (mask) ground truth.

Sub-modules are imported on demand (``maptr_ros.data.synthetic``, ``maptr_ros.data.dense_gt``,
``maptr_ros.data.rig``, ...) so that importing this package stays cheap.
"""
