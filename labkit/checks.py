"""Input checks shared by every module: one wording for one kind of mistake."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from labkit.errors import InvalidInputError


def finite_array(
    name: str, value: ArrayLike, shape: Sequence[int] | int | None = None
) -> np.ndarray:
    """Return ``value`` as a float array after checking its shape and finiteness.

    Raises
    ------
    InvalidInputError
        If the value has the wrong shape or holds NaN or infinity.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None:
        want = (shape,) if isinstance(shape, int) else tuple(shape)
        if arr.shape != want:
            raise InvalidInputError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InvalidInputError(f"{name} holds NaN or infinite values ({arr}); pass finite numbers")
    return arr


def positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and > 0 (or >= 0)."""
    v = float(finite_array(name, value))
    if v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{name} must be {bound}, got {v}")
    return v
