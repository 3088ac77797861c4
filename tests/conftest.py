import sys
from pathlib import Path

import pytest

# Test helpers (reference implementations, fixtures) import as plain modules.
sys.path.insert(0, str(Path(__file__).parent))


def pytest_sessionstart(session):
    """Compile the detector and simulator kernels (or load them from numba's cache) once,
    up front, so that
    the `jointguard serve` subprocesses of the tests load it from the cache instead of each
    compiling it within its start-up deadline."""
    from detector import _kernel
    from sim import _kernel as sim_kernel

    _kernel.warm()
    sim_kernel.warm(sim_kernel.DEFAULT)


@pytest.fixture
def viser_server():
    """A real viser server on a free loopback port, stopped after the test."""
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()
