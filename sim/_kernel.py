"""Which implementation of the simulator's per-cycle arithmetic runs: compiled or numpy.

The same switch as the detector's kernel, `JOINTGUARD_KERNEL` (read once, at import of
`sim`): "auto" (default) the numba kernel (`sim._kernel_impl`) if numba imports, else
numpy; "numba" the kernel, or an ImportError naming the missing package; "numpy" the
pure-numpy path (the reference; numba is never imported). Both give the same bits
(tests/test_sim_kernel.py); the kernel only removes the Python overhead of ~20 small
ufunc calls per control cycle (see docs/sim.md, Speed).
"""

from __future__ import annotations

import os
from types import ModuleType

import numpy as np

from detector._kernel import ENV, load_kernel


def load(choice: str) -> ModuleType | None:
    """The kernel module for `choice` ("auto", "numba", "numpy"), None for numpy."""
    return load_kernel(choice, f"{__package__}._kernel_impl")


#: The process default (`Smoother(compiled=None)` uses it).
DEFAULT: ModuleType | None = load(os.environ.get(ENV, "auto").strip().lower() or "auto")

_warmed = False


def warm(kernel: ModuleType | None) -> None:
    """Compile (or load from numba's cache) `kernel`'s functions now, on dummy data, so the
    first control cycle does not pay for it (every `Smoother()` calls this)."""
    global _warmed
    if kernel is None or _warmed:
        return
    n = 2
    prm = np.ones((8, n))
    kernel.smooth(np.zeros(n), np.zeros((3, n)), prm, False)
    idx = np.zeros((3, n), dtype=np.int64)
    z = np.zeros(n)
    kernel.sense(
        z, z, z, idx, np.zeros((3, n)), np.zeros((3, n)), z, np.ones((10, n)), np.zeros((3, n))
    )
    _warmed = True
