"""REPORT.md and ``reports/figures/`` (``scannav report``, ``make report``).

:mod:`.build` assembles and stages the report; :mod:`.flights` flies the shipped
policies (Table 1, trajectories, 3-D map); :mod:`.generalisation` renders the
Generalisation section (flown by :mod:`scannav.eval.generalisation`);
:mod:`.logs` reads the training logs (learning curves, success from the start
over training, the training table).
"""
