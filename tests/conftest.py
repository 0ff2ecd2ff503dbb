import pytest
import torch

from kan_policy.modules.lazy_compile import set_compile_enabled


@pytest.fixture
def eager_kan():
    """Run the KAN kernels eagerly: compiling them costs more than a tiny test's whole run."""
    previous = set_compile_enabled(False)
    yield
    set_compile_enabled(previous)


@pytest.fixture
def single_thread():
    """One intra-op thread: tiny models run far slower when threads contend on 2 shared cores."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
