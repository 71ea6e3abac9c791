"""Pictures: BEV maps of ground truth vs predictions, camera images with elements projected, tiling.

``bev.draw_bev`` / ``bev.save_bev_png``, ``cameras.draw_on_cameras``, ``tile.tile_cameras`` /
``tile.save_png``. Elements are given as ``vectors`` dicts (cls, pts), (cls, pts) or
(cls, score, pts) tuples, or a decoded ``Prediction`` (see ``elements.as_elements``).
"""
