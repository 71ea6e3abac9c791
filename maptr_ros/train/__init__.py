"""MapTRv2 training: permutation-equivalent GT, hierarchical matching, losses, the trainer.

Modules: ``permutations`` (GT point orders), ``matcher`` (Hungarian matching), ``losses``,
``targets`` (GT tensors), ``datasets`` (frame cache and batches), ``sources`` (synthetic /
nuScenes), ``trainer`` (the loop), ``checkpoint`` (the training checkpoint), ``evaluation``
(official metric over frames), ``eval_model`` (an engine's predictions, BEV pictures) and
``plots``. The commands ``maptr-train`` and ``maptr-eval-model`` are in :mod:`maptr_ros.tools`.
"""
