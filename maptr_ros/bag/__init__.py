"""Bags: synthetic demo bags, the nuScenes converter, replay into the node, scoring and pictures.

Modules: ``io`` (rosbag2 MCAP reading/writing, damaged files), ``typestore`` (message types),
``messages`` (building/reading messages), ``topics`` (names, node parameters), ``remap``
(adapting other converters' bags), ``inputs`` (a bag's frame sets as the node sees them),
``salvage`` (reading damaged MCAP files), and the tools ``demo_bag``, ``nuscenes_to_bag``,
``replay`` / ``offline``, ``score`` and ``draw``.
"""
