"""numba's `njit` as the detector's kernels use it (cached on disk, no GIL) and borrowed
array views (`_borrow`). Imported only by the kernel modules, when numba is present."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import carray, types
from numba import njit as _numba_njit
from numba.extending import intrinsic

#: Every kernel function: without the GIL (`detect`'s threads), numpy's error semantics.
_opts: dict[str, Any] = {"nogil": True, "error_model": "numpy"}


def njit(inline: str = "never", **opts: Any) -> Callable[[Callable], Any]:
    """numba.njit with the compiled code cached on disk (beside the module that defines the
    function, else in numba's user-wide cache directory); where neither is writable numba
    refuses to cache, and the kernel compiles once per process instead (silently: a
    read-only install is normal).

    `inline="always"` on the per-window functions: a call of a compiled function that
    takes a dozen arrays costs more than its work (their fields are passed one by one and
    their reference counts touched): inlined, a sliding cycle takes 18 % less time, and
    the kernel about twice as long to compile (about 20 s on a quiet machine)."""

    def wrap(fn):
        try:
            return _numba_njit(cache=True, inline=inline, **opts)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return _numba_njit(cache=False, inline=inline, **opts)(fn)

    return wrap


@intrinsic
def _data(typingctx, arr):
    """The data pointer of the C-contiguous array `arr` (any other layout: a typing error,
    as `_borrow`'s view would be wrong)."""
    if not isinstance(arr, types.Array) or arr.layout != "C":
        return None

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


@njit(inline="always", **_opts)
def _borrow(a):
    """A view of the C-contiguous `a` without a reference count (NULL meminfo): valid while
    `a` is alive."""
    return carray(_data(a), a.shape)
