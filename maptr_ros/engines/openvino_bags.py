"""The LSS BEV pooling as an embedding bag, in an OpenVINO graph.

The exported graph lifts the frustum and sums it into the BEV cells with a ScatterND ``sum``
(``maptr_ros.model.lss.splat``): ``pooled[cell] += weight[m] * ctx[pixel(m)]`` for every frustum
point m, with the (M, C) product written out first. OpenVINO's CPU plugin runs that ScatterND
on one thread, and the product costs about as much again. :func:`pool_with_bags` rewrites it as
one ``EmbeddingBagOffsets`` (``sum``): the bags are the cells, the table is the context features
of the pixels (N*fH*fW rows, not M), each point's weight its depth weight. The points sorted by
cell, each one's pixel in that order and each cell's first point (:meth:`Bags.inputs`) depend on
the calibration alone: the engine computes them with numpy from the cells the graph gives
(:data:`BAG_CELLS`) when the calibration changes, and feeds them as :data:`BAG_INPUTS`. What runs
every frame is one gather of the weights and the bags, cell by cell on every thread. The sums are
the same, added in the same order within a cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .openvino_graph import upstream_parameters

BAG_INPUTS = ("bag_order", "bag_pixel", "bag_first")
"""The rewritten graph's new inputs: the frustum points in cell order (M,), their pixels with one
extra point of weight 0 at the end (M+1,), each cell's first point in that order (cells,)."""

BAG_CELLS = "bag_cells"
"""The rewritten graph's extra output: the BEV cell of every frustum point (M,) int64."""


@dataclass(frozen=True)
class Bags:
    """The shape of one rewritten pooling: M frustum points over (B*N, D, fH*fW), ``cells`` BEV
    cells (B * bev cells)."""

    points: int
    cells: int
    depth: int
    pixels: int

    def inputs(self, cell: np.ndarray) -> dict[str, np.ndarray]:
        """The cell of every point (M,) -> the :data:`BAG_INPUTS` values (int64)."""
        cell = np.asarray(cell, np.int64).reshape(-1)
        if cell.shape != (self.points,) or cell.min() < 0 or cell.max() >= self.cells:
            raise ValueError(
                f"bag cells: expected {self.points} cells in [0, {self.cells}), got {cell.shape}"
            )
        order = np.argsort(cell, kind="stable")
        pixel = order // (self.depth * self.pixels) * self.pixels + order % self.pixels
        first = np.zeros(self.cells, np.int64)
        np.cumsum(np.bincount(cell, minlength=self.cells)[:-1], out=first[1:])
        # one more point (of weight 0) at the end: OpenVINO refuses a bag that starts at the end
        # of the points, which an empty last cell does
        return {"bag_order": order, "bag_pixel": np.append(pixel, 0), "bag_first": first}


def _static_shape(output) -> list[int] | None:
    shape = output.get_partial_shape()
    return [d.get_length() for d in shape] if shape.is_static else None


def _lift_inputs(updates):
    """The (weight (B, N, D, fH, fW, 1), ctx (B, N, 1, fH, fW, C)) outputs whose product, reshaped
    to (M, C) (and converted), is ``updates``; None if the graph is not that."""
    node = updates.get_node()
    while node.get_type_name() in ("Convert", "Reshape"):
        node = node.input_value(0).get_node()
    if node.get_type_name() != "Multiply":
        return None
    a, b = node.input_value(0), node.input_value(1)
    sa, sb = _static_shape(a), _static_shape(b)
    if sa is None or sb is None or len(sa) != 6 or len(sb) != 6:
        return None
    if sa[-1] != 1:
        a, b, sa, sb = b, a, sb, sa
    if sa[-1] != 1 or sb[2] != 1 or sa[:2] != sb[:2] or sa[3:5] != sb[3:5]:
        return None
    return a, b


def _zeros(output) -> bool:
    node = output.get_node()
    return node.get_type_name() == "Constant" and not np.any(node.get_data())


def pool_with_bags(ov_model, static_inputs) -> Bags | None:
    """Rewrite the lift-and-pool ScatterND of ``ov_model`` (in place) as an embedding bag, where its
    cells depend on ``static_inputs`` (Parameter names) alone; adds the :data:`BAG_INPUTS`
    Parameters and the :data:`BAG_CELLS` Result. None (the model as it was) where there is no
    such ScatterND, e.g. in a BEV-free model."""
    from openvino import Type
    from openvino import opset15 as ops

    for op in ov_model.get_ordered_ops():
        if op.get_type_name() != "ScatterNDUpdate" or op.get_attributes().get("reduction") != "sum":
            continue
        lifted = _lift_inputs(op.input_value(2))
        out_shape = _static_shape(op.output(0))
        if lifted is None or out_shape is None or not _zeros(op.input_value(0)):
            continue
        depends_on = {p.get_friendly_name() for p in upstream_parameters([op.input_value(1)])}
        if not depends_on or not depends_on <= set(static_inputs):
            continue
        weight, ctx = lifted
        b, n, d, fh, fw, _ = _static_shape(weight)
        bags = Bags(points=b * n * d * fh * fw, cells=out_shape[0], depth=d, pixels=fh * fw)
        name, dtype = op.get_friendly_name(), op.get_output_element_type(0)

        def i64(values):
            return ops.constant(np.asarray(values, np.int64))

        order, pixel, first = (
            ops.parameter([size], Type.i64, name=key)
            for key, size in zip(BAG_INPUTS, (bags.points, bags.points + 1, bags.cells))
        )
        table = ops.convert(ops.reshape(ctx, i64([b * n * bags.pixels, out_shape[1]]), False), dtype)
        weights = ops.gather(
            ops.convert(ops.reshape(weight, i64([bags.points]), False), dtype), order, i64(0)
        )
        weights = ops.concat([weights, ops.constant(np.zeros(1), dtype)], 0)
        pooled = ops.embedding_bag_offsets(
            table, pixel, first, None, weights, reduction="sum", name=f"{name}/bags"
        )
        cells = ops.convert(ops.reshape(op.input_value(1), i64([bags.points]), False), Type.i64)
        op.output(0).replace(pooled.output(0))
        result = ops.result(cells, name=BAG_CELLS)
        result.output(0).get_tensor().set_names({BAG_CELLS})
        ov_model.add_results([result])
        for param, key in zip((order, pixel, first), BAG_INPUTS):
            param.output(0).get_tensor().set_names({key})
        ov_model.add_parameters([order, pixel, first])
        return bags
    return None
