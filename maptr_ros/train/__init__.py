"""MapTRv2 training: permutation-equivalent GT, hierarchical matching, losses, trainer, CLIs.

Modules: ``permutations`` (GT point orders), ``matcher`` (Hungarian matching), ``losses``,
``targets`` (GT tensors), ``datasets`` (frame cache and batches), ``sources`` (synthetic /
nuScenes), ``trainer`` (the loop), ``evaluation`` (official metric over frames), ``plots``,
``cli`` (``maptr-train``) and ``eval_model`` (``maptr-eval-model``).
"""
