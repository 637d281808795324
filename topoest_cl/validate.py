"""Input checks shared by every entry point: clear ValueErrors, never a kernel crash."""

from __future__ import annotations

import numbers

import numpy as np

#: The topology stage needs this many points per patch on average.
MIN_POINTS_PER_PATCH = 8


def as_points(points: object, name: str = "points") -> np.ndarray:
    """``points`` as a C-contiguous ``(n, 3) float64`` array, or a ValueError naming the problem."""
    if isinstance(points, np.ndarray):
        arr = points
    else:
        try:
            arr = np.asarray(points)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{name} cannot be read as an (n, 3) numeric array: {exc}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating) or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} contains {int(bad.sum())} rows with NaN or infinite values (first at row {first})")
    return arr


def check_k(k: object, n: int, min_per_patch: int = MIN_POINTS_PER_PATCH) -> int:
    """``k`` as an int in ``[1, n / min_per_patch]``, or a ValueError saying why not."""
    if isinstance(k, bool) or not isinstance(k, numbers.Integral):
        raise ValueError(f"k must be an integer, got {k!r}")
    k = int(k)
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    if k > n:
        raise ValueError(f"k={k} is larger than the number of points ({n})")
    if k * min_per_patch > n:
        raise ValueError(
            f"k={k} is too large for {n} points: patches would hold fewer than {min_per_patch} points "
            f"on average, which the topology stage needs; use k <= {n // min_per_patch}"
        )
    return k
