"""Thread counts for batch-1 work: evaluation, ``play``, ``watch``, ``report``, ``make demo``, the ROS node.

One env and one observation at a time leave nothing to split: a second torch thread or a
numba pool only adds hand-offs, and their idle workers spin on the cores the other
library needs. On the 2-core development machine, under load, the demo's flights took
48 s with numba's default pool and 20 s with one thread each (torch's convolutions
alone 15.3 s vs 0.45 s, the ray caster 5.8 s vs 0.3 s). Training keeps its own
settings (``TrainConfig.torch_threads`` and ``NUMBA_NUM_THREADS``): its batched
kernels do use the threads.
"""

from __future__ import annotations


def single_numba_thread() -> None:
    """Run numba's parallel kernels on one thread, for calls from the calling thread (numba's count is
    per thread, so call it on the thread that runs the kernels). No torch import: the ROS node's path.

    The onboard detector on one 64x64 frame: 0.05-0.09 ms on one thread, 7.8 ms with a 2-thread
    pool on the 2-core machine while another process used the cores."""
    import numba

    numba.set_num_threads(1)


def single_env_threads() -> None:
    """One torch thread for the process, one numba thread for kernels launched from the calling thread."""
    import torch

    torch.set_num_threads(1)
    single_numba_thread()
