"""Pictures: BEV maps of ground truth vs predictions, camera images with elements projected, tiling.

``bev.draw_bev`` / ``bev.save_bev_png``, ``cameras.draw_on_cameras``, ``tile.tile_cameras`` /
``tile.save_png``, ``sample.draw_sample``. Elements are ``list[maptr_ros.elements.MapElement]`` in
the lidar frame (``elements_from_vectors`` / ``elements_from_prediction`` convert other shapes);
colours are the vocabulary's palette (``class_color_bgr``).
"""
