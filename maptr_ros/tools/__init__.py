"""The command-line front ends (argument parsing and ``main``), one module per tool, named for it.

``replay`` (``maptr-replay``), ``score_bag`` (``maptr-score-bag``), ``draw_bag``
(``maptr-draw-bag``), ``make_demo_bag`` (``maptr-make-demo-bag``), ``convert_nuscenes``
(``maptr-convert-nuscenes``) and ``demo`` (``maptr-demo``). The work itself is done by the
libraries (:mod:`maptr_ros.bag`, :mod:`maptr_ros.demo`); every ``main`` follows
:mod:`maptr_ros.cli_errors` (one line and exit 1 for a refused input, never a traceback).
"""
