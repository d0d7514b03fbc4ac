"""The reproduction pipeline: train → watch → ship → ablate → report → demo (docs/reproduction.md).

Each module is named for what it makes:

* :mod:`.train`: a training run folder (``scannav train``);
* the success from the start of each checkpoint (``scannav watch``) is
  :mod:`scannav.eval.watch`'s evals.csv;
* :mod:`.ship`: the shipped policy files and their training logs (``scannav ship``);
* :mod:`.ablation`: the start-scheme ablation runs, table and figure (``scannav ablate``);
* :mod:`.report`: REPORT.md and its figures (``scannav report``), from the flights
  (:mod:`.report.flights`) and the logs (:mod:`.report.logs`);
* :mod:`.demo`: the ``make demo`` flights, table, figures and videos (``scannav demo``).

The command line (:mod:`scannav.cli`) only parses arguments and calls these.
"""
