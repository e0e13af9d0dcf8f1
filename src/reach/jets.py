r"""Truncated Taylor polynomials in three variables (jets): exact derivatives of explicit maps.

A jet of order ``K`` at a point ``x0`` of ``R^3`` is the Taylor polynomial of a function
``g`` there, ``sum_{|alpha| <= K} c_alpha u^alpha`` with ``c_alpha = D^alpha g(x0) / alpha!``
(``u = x - x0``). Sums, products and smooth scalar functions of jets are jets of the results
(the Leibniz and chain rules, truncated at order ``K``): an explicit formula evaluated on jets
gives its derivatives up to order ``K`` exactly, up to the rounding of the arithmetic (no step
size, no integration). :mod:`~rgocp.reach.axisymmetric_taylor` evaluates the closed-form motion
of an axisymmetric body this way.

Coefficients are stored along the first axis, shape ``(M, ...)``, monomials ordered by degree
(:func:`monomials`), so a batch of jets (of vectors, samples, ...) is one array and every
operation is vectorised: a product gathers the coefficient pairs of each monomial and sums them
in contiguous blocks. Jets of one variable (coefficients of ``1, P, P^2, ...``) are arrays
``(K + 1, ...)`` (:func:`univariate_product`, :func:`univariate_compose`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "compose",
    "homogeneous_bound",
    "monomials",
    "product",
    "univariate_compose",
    "univariate_product",
    "variables",
]

#: Derivatives ``[g(x), g'(x), ..., g^(K)(x)]`` of a scalar function at the values ``x``.
Derivatives = Callable[[np.ndarray, int], list[np.ndarray]]


@functools.cache
def monomials(order: int) -> tuple[tuple[int, int, int], ...]:
    """Exponents ``alpha`` of the monomials of degree at most ``order`` in three variables,
    by degree (the constant first, then ``u_1, u_2, u_3``, ...)."""
    return tuple(
        (i, j, d - i - j)
        for d in range(order + 1)
        for i in range(d, -1, -1)
        for j in range(d - i, -1, -1)
    )


@functools.cache
def _product_table(order: int, low: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """For each monomial of degree at least ``low``: the index pairs ``(i, j)`` of monomials,
    ``i`` of degree at least ``low``, whose product it is (degree at most ``order``)."""
    mono = monomials(order)
    index = {m: k for k, m in enumerate(mono)}
    groups: dict[int, list[tuple[int, int]]] = {}
    for i, a in enumerate(mono):
        for j, b in enumerate(mono):
            s = (a[0] + b[0], a[1] + b[1], a[2] + b[2])
            if sum(a) >= low and sum(s) <= order:
                groups.setdefault(index[s], []).append((i, j))
    return tuple(
        (np.array([p[0] for p in groups[k]]), np.array([p[1] for p in groups[k]]))
        for k in range(len(mono))
        if sum(mono[k]) >= low
    )


def product(
    a: np.ndarray, b: np.ndarray, order: int, low: int = 0, out: np.ndarray | None = None
) -> np.ndarray:
    """The jet of the product, coefficients ``(M, ...)`` (``a``, ``b`` broadcast after the
    first axis). ``low``: ``a`` has no terms of degree below it (fewer pairs). ``out``: an
    array (or a strided view) of the result's shape to write it into."""
    M = len(monomials(order))
    if out is None:
        out = np.zeros((M, *np.broadcast_shapes(a.shape[1:], b.shape[1:])))
    groups = _product_table(order, low)
    out[: M - len(groups)] = 0.0
    for k, (i, j) in enumerate(groups, start=M - len(groups)):
        np.einsum("p...,p...->...", a[i], b[j], out=out[k])
    return out


def compose(a: np.ndarray, functions: Sequence[Derivatives], order: int) -> list[np.ndarray]:
    """``g(a)`` for each ``g`` of ``functions``: the Taylor series of ``g`` at the value of
    ``a`` applied to ``a``'s part without constant term (whose powers above ``order`` vanish);
    the powers are shared."""
    rest = a.copy()
    rest[0] = 0.0
    powers = [rest]
    for k in range(2, order + 1):
        powers.append(product(powers[-1], rest, order, low=k - 1))
    out = []
    for derivatives in functions:
        g = derivatives(a[0], order)
        c = np.zeros(np.broadcast_shapes(a.shape, (1, *np.shape(g[0]))))
        c[0] = g[0]
        for k in range(1, order + 1):
            c += powers[k - 1] * (g[k] / math.factorial(k))
        out.append(c)
    return out


def variables(points: np.ndarray, order: int) -> np.ndarray:
    """The coordinate jets at ``points``, shape (N, 3) -> (M, 3, N): ``x_i = points_i + u_i``."""
    c = np.zeros((len(monomials(order)), 3, len(points)))
    c[0] = np.asarray(points, float).T
    for i in range(3):
        c[1 + i, i] = 1.0  # the monomials of degree one are u_1, u_2, u_3 in that order
    return c


def univariate_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of jets of one variable, coefficients ``(K + 1, ...)``, truncated at ``K``."""
    out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
    for k in range(len(out)):
        for i in range(k + 1):
            out[k] += a[i] * b[k - i]
    return out


def univariate_compose(a: np.ndarray, derivatives: Derivatives) -> np.ndarray:
    """``g(a)`` for a jet of one variable, coefficients ``(K + 1, ...)``."""
    order = len(a) - 1
    rest = a.copy()
    rest[0] = 0.0
    g = derivatives(a[0], order)
    out = np.zeros_like(a)
    out[0] = g[0]
    power = rest
    for k in range(1, order + 1):
        out = out + power * (g[k] / math.factorial(k))
        power = univariate_product(power, rest)
    return out


def homogeneous_bound(coefficients: np.ndarray, degree: int, order: int) -> np.ndarray:
    r"""Upper bounds of ``sup_{|a| = |u| = 1} a . P_j(u)`` for jets of vectors, ``(M, 3, ...)``
    -> ``(...)``, squared (the caller takes the root after its own margin).

    ``P_j`` is the part of degree ``j = degree`` of the vector polynomial (``P_j(u) = D^j g
    [u, ..., u] / j!``). By Cauchy-Schwarz with the multinomial weights ``w_alpha = j! /
    alpha!``, for every unit ``a``: ``|sum_alpha (a . c_alpha) u^alpha| <= sqrt(sum_alpha (a .
    c_alpha)^2 / w_alpha) sqrt(sum_alpha w_alpha u^(2 alpha))``, and the second root is
    ``|u|^j = 1`` (the multinomial theorem). The first is ``sqrt(a^T G a)`` with ``G =
    sum_alpha c_alpha c_alpha^T / w_alpha`` (3x3, positive semidefinite), at most
    ``sqrt(lambda_max(G))``; ``lambda_max(G) = |G|`` is bounded above by
    :func:`~rgocp.reach.matrix_norms.largest_singular_value` (rounding included).
    """
    from .matrix_norms import largest_of_components

    mono = monomials(order)
    idx = [k for k, m in enumerate(mono) if sum(m) == degree]
    weights = np.array(
        [math.factorial(degree) / math.prod(math.factorial(e) for e in mono[k]) for k in idx]
    )
    c = coefficients[idx]  # (m, 3, ...)
    G = np.einsum("mi...,mj...,m->ij...", c, c, 1.0 / weights)
    return largest_of_components(np.ascontiguousarray(G))


def sin_derivatives(x: np.ndarray, order: int) -> list[np.ndarray]:
    """``sin`` and its derivatives."""
    return [np.sin(x + k * np.pi / 2) for k in range(order + 1)]


def cos_derivatives(x: np.ndarray, order: int) -> list[np.ndarray]:
    """``cos`` and its derivatives."""
    return [np.cos(x + k * np.pi / 2) for k in range(order + 1)]


def sqrt_derivatives(x: np.ndarray, order: int) -> list[np.ndarray]:
    """``sqrt`` and its derivatives (positive ``x``)."""
    out, coefficient = [], 1.0
    for k in range(order + 1):
        out.append(coefficient * x ** (0.5 - k))
        coefficient *= 0.5 - k
    return out


def reciprocal_derivatives(x: np.ndarray, order: int) -> list[np.ndarray]:
    """``1 / x`` and its derivatives (non-zero ``x``)."""
    return [(-1.0) ** k * math.factorial(k) * x ** (-1.0 - k) for k in range(order + 1)]
