"""Fixtures of the training tests."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread: tiny networks run no faster on more, and two threads on a busy
    two-core machine slow each other down many times over (OpenMP barriers per time step)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
