"""Shared fixtures."""

import numba
import pytest
import torch


@pytest.fixture(scope="module")
def one_torch_thread():
    """Batch-1 inference: one torch thread (two fight numba's pool on the 2-core machine); restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def restore_thread_counts():
    """CLI commands call scannav.threads.single_env_threads(); give the next test the counts it started with."""
    t, n = torch.get_num_threads(), numba.get_num_threads()
    yield
    torch.set_num_threads(t)
    numba.set_num_threads(n)
