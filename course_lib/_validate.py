"""Input checks shared by every module: clear errors that name the quantity and what was expected."""
from __future__ import annotations

import numpy as np


def as_array(name: str, value, *, ndim: int | None = None, shape: tuple | None = None,
             finite: bool = True, dtype=float) -> np.ndarray:
    """Return `value` as a float array, or raise ValueError naming `name`.

    `shape` may contain None for a free dimension, e.g. (None, 3).
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be numeric, got {type(value).__name__}: {exc}") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        where = tuple(int(i) for i in bad[0])
        raise ValueError(f"{name} contains NaN or inf (first at index {where if len(where) != 1 else where[0]})")
    return arr


def as_vector(name: str, value, n: int | None = None, **kw) -> np.ndarray:
    arr = as_array(name, value, **kw)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a vector, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} must have length {n}, got {arr.shape[0]}")
    return arr


def as_spd(name: str, value, n: int | None = None) -> np.ndarray:
    """A symmetric positive-definite (n, n) matrix, or ValueError."""
    arr = as_array(name, value, ndim=2)
    if arr.shape[0] != arr.shape[1] or (n is not None and arr.shape[0] != n):
        want = f"({n}, {n})" if n is not None else "square"
        raise ValueError(f"{name} must be {want}, got shape {arr.shape}")
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(arr).max(initial=0.0)))):
        raise ValueError(f"{name} must be symmetric")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite (Cholesky failed; smallest eigenvalue "
                         f"{np.linalg.eigvalsh(arr).min():.3g})") from None
    return arr


def positive(name: str, value) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v
