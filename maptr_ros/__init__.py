"""maptr_ros: MapTRv2 online vectorized HD maps for ROS 2."""
