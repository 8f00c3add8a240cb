"""Test-session settings shared by every test module."""

import os

# scikit-learn's array-API checks (and scipy's array-API support) need this set
# before scipy is first imported; the test processes of pytest-xdist inherit it.
os.environ.setdefault("SCIPY_ARRAY_API", "1")

import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def one_thread_per_test_process():
    """One BLAS and one torch thread in each test process.

    The suite runs on two processes (``pytest -n 2``) on two cores. Multi-threaded
    BLAS in each of them oversubscribes the cores, and OpenBLAS's spinning threads
    then make a 1024 x 1024 Cholesky factorization tens of times slower.
    """
    with threadpool_limits(limits=1):
        try:
            import torch
        except ImportError:
            yield
            return
        previous = torch.get_num_threads()
        torch.set_num_threads(1)
        yield
        torch.set_num_threads(previous)
