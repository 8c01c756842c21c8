"""Bezier polynomials of the paper's Eq. (11) and their derivatives in s."""

from __future__ import annotations

from math import comb

import numpy as np


def bernstein_basis(order: int, s: float) -> np.ndarray:
    """Bernstein basis b_k(s) = C(M, k) s^k (1 - s)^(M - k), k = 0..M."""
    k = np.arange(order + 1)
    binomials = np.array([comb(order, i) for i in k], dtype=float)
    return binomials * s**k * (1.0 - s) ** (order - k)


def bezier(coefficients: np.ndarray, s: float) -> np.ndarray:
    """f(s) = sum_k a_k b_k(s) for coefficients of shape (n, M + 1)."""
    coefficients = np.asarray(coefficients, dtype=float)
    return coefficients @ bernstein_basis(coefficients.shape[1] - 1, s)


def bezier_derivative_coefficients(coefficients: np.ndarray) -> np.ndarray:
    """Coefficients of df/ds: M (a_{k+1} - a_k), a Bezier of order M - 1."""
    coefficients = np.asarray(coefficients, dtype=float)
    order = coefficients.shape[1] - 1
    return order * np.diff(coefficients, axis=1)


def bezier_derivatives(coefficients: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, df/ds, d2f/ds2) at s."""
    first = bezier_derivative_coefficients(coefficients)
    second = bezier_derivative_coefficients(first)
    return bezier(coefficients, s), bezier(first, s), bezier(second, s)
