import pytest
import torch as th


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tests are CPU-only with one torch thread (deterministic, and fair on 2 cores)."""
    previous = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(previous)
