"""Input checks shared by the streaming, batch and residual paths."""

from __future__ import annotations

import numpy as np

__all__ = ["check_sample"]


def check_sample(name: str, x: object, shape: tuple[int, ...]) -> np.ndarray:
    """`x` as a float64 array of `shape`, or a ValueError naming the problem."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == shape:
        return x  # the common case, once per signal and cycle: no dtype tests
    arr = np.asarray(x)
    if arr.dtype == bool or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr.astype(np.float64, copy=False)
