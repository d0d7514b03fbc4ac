"""The start-scheme ablation (paper §3.1, ``scannav ablate``): neither, RSP only, RSP+CSS.

:mod:`.runs` trains the run folders (:class:`~.runs.AblationConfig`,
:func:`~.runs.run_ablation`), :mod:`.table` reads them back into the summary
and ``ablation.md``, :mod:`.figure` draws ``ablation.png`` and :mod:`.report`
writes all three. REPORT.md's ablation section (:mod:`scannav.reproduce.report.build`)
reads the same folders.
"""
