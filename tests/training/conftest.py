"""What every training test shares: one torch thread, as the reproduction trains, so that equal
runs give equal bits."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread for the test, restored after it."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
