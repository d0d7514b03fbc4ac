"""Thread counts for batch-1 work: evaluation, ``play``, ``watch``, ``report`` and ``make demo``.

One env and one observation at a time leave nothing to split: a second torch thread or a
numba pool only adds hand-offs, and their idle workers spin on the cores the other
library needs. On the 2-core development machine, under load, the demo's flights took
48 s with numba's default pool and 20 s with one thread each (torch's convolutions
alone 15.3 s vs 0.45 s, the ray caster 5.8 s vs 0.3 s). Training keeps its own
settings (``TrainConfig.torch_threads`` and ``NUMBA_NUM_THREADS``): its batched
kernels do use the threads.
"""

from __future__ import annotations


def single_env_threads() -> None:
    """Use one torch thread and one numba thread in this process from now on."""
    import numba
    import torch

    torch.set_num_threads(1)
    numba.set_num_threads(1)
