"""Norms that turn a residual vector into a non-negative cost (MJPC style).

Each norm maps a residual ``r`` of shape ``(..., dim)`` to a value of shape
``(...)``. The gradient and Hessian with respect to ``r`` are what iLQG's
Gauss-Newton cost Hessian needs: ``l_xx ~ J^T H J`` with ``J = dr/dx``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from labkit.errors import UnknownNameError


@dataclass(frozen=True)
class Norm:
    """A norm with its value, gradient and Hessian in the residual."""

    name: str
    doc: str
    value: Callable[[np.ndarray, float], np.ndarray]
    grad: Callable[[np.ndarray, float], np.ndarray]
    hess: Callable[[np.ndarray, float], np.ndarray]


def _quad_value(r: np.ndarray, p: float) -> np.ndarray:
    return 0.5 * np.sum(r * r, axis=-1)


def _quad_grad(r: np.ndarray, p: float) -> np.ndarray:
    return r.copy()


def _quad_hess(r: np.ndarray, p: float) -> np.ndarray:
    eye = np.eye(r.shape[-1])
    return np.broadcast_to(eye, r.shape + (r.shape[-1],)).copy()


def _sabs_value(r: np.ndarray, p: float) -> np.ndarray:
    return np.sqrt(np.sum(r * r, axis=-1) + p * p) - p


def _sabs_grad(r: np.ndarray, p: float) -> np.ndarray:
    s = np.sqrt(np.sum(r * r, axis=-1, keepdims=True) + p * p)
    return r / s


def _sabs_hess(r: np.ndarray, p: float) -> np.ndarray:
    # d2/dr2 sqrt(|r|^2 + p^2) = I/s - r r^T / s^3: positive semi-definite.
    s = np.sqrt(np.sum(r * r, axis=-1) + p * p)[..., None, None]
    eye = np.eye(r.shape[-1])
    return eye / s - r[..., :, None] * r[..., None, :] / s**3


def _cosh_value(r: np.ndarray, p: float) -> np.ndarray:
    return np.sum(p * p * (np.cosh(r / p) - 1.0), axis=-1)


def _cosh_grad(r: np.ndarray, p: float) -> np.ndarray:
    return p * np.sinh(r / p)


def _cosh_hess(r: np.ndarray, p: float) -> np.ndarray:
    return np.cosh(r / p)[..., :, None] * np.eye(r.shape[-1])


#: Every norm, by the name a residual term takes.
NORMS: dict[str, Norm] = {
    "quadratic": Norm("quadratic", "0.5 * |r|^2", _quad_value, _quad_grad, _quad_hess),
    "smooth_abs": Norm(
        "smooth_abs",
        "sqrt(|r|^2 + p^2) - p: quadratic near 0, linear far away",
        _sabs_value,
        _sabs_grad,
        _sabs_hess,
    ),
    "cosh": Norm(
        "cosh",
        "p^2 (cosh(r/p) - 1): quadratic near 0, a soft wall far away",
        _cosh_value,
        _cosh_grad,
        _cosh_hess,
    ),
}


def get(name: str) -> Norm:
    """Return a norm by name.

    Raises
    ------
    UnknownNameError
        If no norm of that name exists; the message lists the valid names.
    """
    try:
        return NORMS[name]
    except KeyError:
        raise UnknownNameError(
            f"unknown norm {name!r}; valid norms are: {', '.join(sorted(NORMS))}"
        ) from None
