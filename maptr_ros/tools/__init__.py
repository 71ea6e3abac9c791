"""The command-line front ends (argument parsing, printing and ``main``), one module per tool,
named for it; every console script of the package is one of them.

Bags: ``replay`` (``maptr-replay``), ``score_bag`` (``maptr-score-bag``), ``draw_bag``
(``maptr-draw-bag``), ``make_demo_bag`` (``maptr-make-demo-bag``), ``convert_nuscenes``
(``maptr-convert-nuscenes``), ``convert_av2`` (``maptr-convert-av2``) and ``demo``
(``maptr-demo``). Models: ``train`` (``maptr-train``), ``eval_model`` (``maptr-eval-model``),
``eval`` (``maptr-eval``), ``import_checkpoint`` (``maptr-import-checkpoint``), ``export``
(``maptr-export``). Data: ``preview_world`` (``maptr-preview-world``). ``common_args``: the
options several tools share. The work itself is done by the libraries (:mod:`maptr_ros.bag`,
:mod:`maptr_ros.demo`, :mod:`maptr_ros.train`, :mod:`maptr_ros.eval`, :mod:`maptr_ros.model`,
:mod:`maptr_ros.engines`); every ``main`` follows :mod:`maptr_ros.cli_errors` (one line and exit
1 for a refused input, never a traceback).
"""
