"""The bag library: reading and writing rosbag2 MCAP bags, synthetic demo bags, the nuScenes
conversion, replay into the node, scoring and pictures of recordings.

Modules: ``io`` (rosbag2 MCAP reading/writing, damaged files), ``salvage`` (reading damaged MCAP
files), ``typestore`` (message types), ``messages`` (building/reading messages), ``topics`` (names,
node parameters), ``remap`` (adapting other converters' bags), ``inputs`` (a bag's frame sets as
the node sees them), ``replay_options`` (settings and metadata of a replay), ``replay`` (live, DDS)
and ``offline`` (in-process), ``demo_bag``, ``nuscenes_to_bag``, ``score`` and ``draw``. The
command-line tools that drive them are in :mod:`maptr_ros.tools`.
"""
