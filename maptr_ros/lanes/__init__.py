"""Planner-ready map from map elements: lanes (borders, centerline, width, neighbours, lane graph)
and a drivable-area grid. Pure Python (numpy, shapely): no model, no ROS."""
