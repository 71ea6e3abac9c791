"""Cameras left at their default follow the model: the camera names a model file's config gives
(the seven AV2 ring cameras) replace the six nuScenes names of :class:`~.node_params.NodeParams`."""

from __future__ import annotations

from .node_params import NodeParams


def follow_model_cameras(params: NodeParams, cam_names) -> NodeParams:
    """``params`` with ``cameras`` = a model's camera names (lower case) where ``cameras`` is left
    at its default (the six nuScenes cameras) and the model names others (the seven AV2 ring
    cameras); ``anchor_camera``, left at its default, follows to the model's first camera.
    Otherwise ``params`` itself (an explicit ``cameras`` always wins).

    Raises:
        ValueError: an explicit ``anchor_camera`` that is not among the model's cameras.
    """
    default = NodeParams()
    names = [str(c).lower() for c in cam_names]
    if list(params.cameras) != default.cameras or not names or names == default.cameras:
        return params
    anchor = names[0] if params.anchor_camera == default.anchor_camera else params.anchor_camera
    return params.with_values({"cameras": names, "anchor_camera": anchor})


def with_model_cameras(params: NodeParams) -> NodeParams:
    """:func:`follow_model_cameras` with the camera names of ``params.model_file``'s config, for
    tools that do not load the model themselves (the live replay); the node follows the model its
    pipeline loaded. Read only where ``cameras`` is at its default ('' = the shipped weights,
    nuScenes cameras). A model file that cannot be read leaves ``params`` as they are: the
    pipeline then reports the file."""
    if not params.model_file or list(params.cameras) != NodeParams().cameras:
        return params
    from maptr_ros.model.checkpoint import read_model_file
    from maptr_ros.model.config import ModelConfig

    try:
        blob = read_model_file(params.model_file)
        cfg = ModelConfig.from_dict(blob["config"], source=params.model_file, version=blob["config_version"])
    except (OSError, TypeError, ValueError):
        return params
    return follow_model_cameras(params, cfg.cam_names)
