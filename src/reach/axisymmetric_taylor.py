r"""A certified pad for an axisymmetric body with an exact world-frame rate, from the exact
Taylor polynomial of the closed-form motion at every sample.

The orientation-only case of :func:`~rgocp.reach.axisymmetric.closed_form_pad` (rate known in
the world frame, ``omega_radius = 0``), where that pad's product-rule bounds of the second
derivative were about 9 times the true one (J = (30, 30, 50), world rate 0.25 rad/s, 30 s:
117.7 against 13.0 m/rad^2) and its first-derivative bound 1.75 times (6.2 against 3.55 m/rad).
Here the derivatives at the samples are exact and only a remainder of order ``K + 1`` in the
covering radius is bounded globally.

Notation as in :mod:`~rgocp.reach.axisymmetric`: ``J = a I + (c - a) n n^T``, ``R0 = Ro
exp(hat(xi))`` with ``|xi| <= rho``, world rate ``omega`` (exact), grasp ``r`` (body frame),
``f(xi) = R(t; xi) r``. Write ``eps = (a - c) / a``, ``m = R0 n`` (the symmetry axis at ``t =
0``), ``theta = t eps (m . omega)`` and ``v = t omega - theta m``; ``T = t |eps| |omega|``.

Derivation
----------
1. **The map.** By the closed form (:mod:`~rgocp.reach.axisymmetric`, world frame: ``h / a =
   omega - eps (m . omega) m``) ``f = E(v) R0 E(theta n) r`` with ``E(y) = exp(hat(y))``, and
   ``R0 E(theta n) r = cos(theta) R0 r + sin(theta) R0 (n x r) + (1 - cos(theta)) (n . r) m``.
   With ``E(y) z = z + A(|y|^2) y x z + B(|y|^2) (y (y . z) - |y|^2 z)``, ``A(s) = sin(sqrt s)
   / sqrt s`` and ``B(s) = (1 - cos(sqrt s)) / s`` (entire in ``s``), ``f`` is an explicit
   composition of products, sums, ``sin``, ``cos``, ``sqrt`` and ``1 / x``.
2. **Exact derivatives at the samples.** Evaluating step 1 on jets of order ``K``
   (:mod:`~rgocp.reach.jets`) at each sample ``x_k`` gives the Taylor polynomial ``f(x_k + u) =
   sum_{j <= K} P_j(u) + O(|u|^{K+1})``, ``P_j(u) = D^j f(x_k)[u, ..., u] / j!``, exactly up to
   rounding (``A`` and ``B`` by their power series where ``|y|^2 < 1``, by ``sqrt``, ``sin`` and
   ``1 / x`` elsewhere). Bounds: ``S_1 >= |Df(x_k)|`` (the spectral norm,
   :func:`~rgocp.reach.matrix_norms.largest_of_components`) and ``S_j >= sup_{|a| = |u| = 1}
   a . P_j(u)`` for ``2 <= j <= K`` (:func:`~rgocp.reach.jets.homogeneous_bound`).
3. **A global bound of order K + 1.** Over the whole ball, ``|D^{K+1} f| <= B_{K+1}`` (as a
   multilinear map, unit vectors), from the factors of step 1:
   (a) every derivative of ``y -> E(y)`` at a real ``y`` has norm at most 1: the Dyson series
   ``d^j exp(X)[Y_1..Y_j] = sum_sigma int_{simplex} e^{s_0 X} Y_sigma1 e^{s_1 X} ...
   Y_sigmaj e^{s_j X}`` has ``j!`` orderings of a simplex of volume ``1 / j!`` and orthogonal
   exponentials (``X`` skew), and ``|hat(y)| = |y|``. So ``|D^j R0| <= 1`` for every ``j``,
   ``|D^j m| <= 1``, and ``|D^j theta| <= T`` (``theta`` is linear in ``m``; ``|theta| <= T``).
   (b) ``D^j v = -sum_i C(j, i) D^i theta D^{j - i} m``, so ``|D^j v| <= 2^j T =: V_j``
   (``j >= 2``); and ``V_1 = T``: ``Dv u = -(Dtheta u) m - theta (y x m)`` with ``y = P0 u``,
   ``|y| <= |u|``, two orthogonal parts, ``Dtheta u = t eps omega_perp . (y x m)``, so ``|Dv
   u|^2 <= (t eps)^2 |y x m|^2 (|omega_perp|^2 + (m . omega)^2) <= T^2 |u|^2``.
   (c) Faa di Bruno with (a): ``|D^i E(v(x))| <= Y_i(V_1, ..., V_i)`` and ``|D^l E(theta(x)
   n)| <= Y_l(T, ..., T)``, ``Y`` the complete Bell polynomials. (d) Leibniz on the product of
   step 1: ``B_{K+1} = |r| sum_{i + j + l = K + 1} (K + 1)! / (i! j! l!) Y_i(V) Y_l(T)``.
   Polynomial in ``t``: no Gronwall.
4. **Taylor at the sample, anchored at the maximiser.** For a unit ``a`` let ``x*`` maximise
   ``phi = a . f`` over the ball, with the KKT conditions of
   :mod:`~rgocp.reach.product_pad` (one block): ``grad phi(x*) = lambda x* / rho``, ``lambda >=
   0``, zero unless ``|x*| = rho``. For a sample ``x_k`` with ``e = x_k - x*``, ``|e| <= l``,
   let ``g(s) = phi(x* + s e)``. Expanding ``g(0)`` and ``g'(0)`` about ``s = 1`` (orders ``K``
   and ``K - 1``, Lagrange remainders ``B l^{K+1} / (K + 1)!`` and ``B l^{K+1} / K!``):

   .. math:: g(1) - g(0) - g'(0) = \sum_{j=2}^{K} (-1)^j \frac{j - 1}{j!} g^{(j)}(1) + R,
             \qquad |R| \le \frac{K + 2}{(K + 1)!} B_{K+1} l^{K+1},

   and ``|g^{(j)}(1)| = j! |a . P_j(e)| <= j! S_j l^j``. So ``phi(x_k) >= phi(x*) + g'(0) -
   C(l)`` with ``C(l) = sum_{j=2}^K (j - 1) S_j l^j + (K + 2) B_{K+1} l^{K+1} / (K + 1)!``.
5. **The gradient term.** ``g'(0) = lambda x* . e / rho = -lambda |e|^2 / (2 rho)`` when
   ``x_k`` and ``x*`` both lie on the sphere, and ``lambda = |a^T Df(x*)| <= |Df(x*)|``.
   Expanding ``Df`` about ``x_k`` (order ``K - 1``) and using that a symmetric multilinear
   form on a Hilbert space has the norm of its diagonal (Banach), ``|D^j f(x_k)[e^{j-1}, w]|
   <= j! S_j l^{j-1} |w|``: ``|Df(x)| <= Lambda(l) = S_1 + sum_{j=2}^K j S_j l^{j-1} + B_{K+1}
   l^K / K!`` wherever ``|x - x_k| <= l``.
6. **The cases** (:mod:`~rgocp.reach.product_pad`, steps 2 and 4, one block). ``lambda > 0``:
   the boundary sample within the covering chord ``c`` of ``x*``; the miss is at most
   ``max_k (Lambda_k(c_k) c_k^2 / (2 rho) + C_k(c_k))`` over the boundary samples, ``c_k <= c``
   the largest chord from sample ``k`` to its Voronoi cell on the sphere (``x*`` lies in the
   cell of some sample; :func:`_cell_chords`). ``lambda = 0``: any
   sample within the covering radius ``delta``; at most ``max_k C_k(delta)`` over all samples.
   The second-order pad is the larger; the first-order pad ``max_k Lambda_k(delta) delta``
   (every point is within ``delta`` of a sample, step 5) is also certified.
7. **Orders per sample.** Steps 2 to 6 hold at every order ``K >= 2`` and sample by sample, so
   each sample may use its own order, or the smaller of two orders' bounds. The boundary
   samples take ``K``; the interior ones, which serve only the ``lambda = 0`` case, take ``K -
   1`` first and ``K`` only where that bound exceeds the boundary case at some time (on the
   1000-sample case none do: half the time of order ``K`` everywhere, the same pads).

Computation: step 1 is regrouped (:func:`taylor_coefficients`) so that every jet of three
variables is formed once, independent of time, and each time is a batched matrix product of
those with the jets of one variable of its time-dependent factors.

Measured (``python -m rgocp.bench hard``, J = (30, 30, 50), world rate 0.25 rad/s, grasp (1, 1,
0) m, ``rho = 0.17``, 30 s; the 2e4 realisations' bare-hull miss 4.45 mm at 300 boundary
samples): the product-rule pad of :func:`~rgocp.reach.axisymmetric.closed_form_pad` was 49.9 mm
(its boundary case: a gradient term of 11.8 mm from a first-derivative bound of 6.22 m/rad,
the true largest being 3.55, and a curvature term of 38.1 mm from 117.7 m/rad^2, the true
largest 13.0); this pad is 11.7 mm (7.0 + 4.7), 2.63 times the miss (12.7 mm with the
covering chord for every cell instead of step 6's ``c_k``). With 1000 boundary samples 3.19 mm
against a miss of 1.08 (2.95 times: the gradient term, 1.98 mm, is already 1.8 times the
miss, whatever the curvature bound).

Assumptions and failure: as in :mod:`~rgocp.reach.axisymmetric` (two moments equal in floating
point, the closed form exact; the caller keeps the other bounds otherwise), and ``omega_radius =
0`` with the rate in the world frame and ``|xi| < 1`` at every sample (the caller,
:func:`~rgocp.reach.axisymmetric.closed_form_pad`, takes its product-rule pad otherwise). The
jets carry the rounding of a few hundred operations on numbers of size ``|r| (1 + T)^K``
(about ``1e-13`` relative, checked against an independent closed form in
tests/test_axisymmetric_taylor.py); each ``S_j`` and ``B`` is enlarged by ``1e-9`` of itself
and each ``S_j`` by ``1e-12 |r|`` per unit, far above it. ``|v| > 0`` is not needed (the series
of ``A`` and ``B``). Where the pad reaches the grasp radius the caller refuses with these
numbers; ``B_{K+1}`` grows like ``(2 T + 1)^{K+1}``, so over long horizons or coarse covers the
remainder dominates and the pad grows: it never becomes uncertified.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..geometry import so3
from . import jets
from .axisymmetric import ClosedFormPad, _motion, closed_form_pad, symmetry
from .matrix_norms import largest_of_components

__all__ = [
    "TAYLOR_ORDER",
    "axisymmetric_pad",
    "remainder_bound",
    "taylor_coefficients",
    "taylor_pad",
]

#: The order ``K`` of the exact Taylor polynomial (step 2): the remainder of order 5 costs
#: about 0.3 mm at 30 s on the hard case (J = (30, 30, 50), 0.25 rad/s, 300 samples).
TAYLOR_ORDER = 4

#: Relative and absolute (per metre of grasp radius) enlargement of each ``S_j`` for rounding.
_ROUNDING = (1e-9, 1e-12)

#: Samples per batch of jets (memory: about 40 kB per sample and time step at order 4).
_CHUNK = 512

#: Power-series terms of ``A`` and ``B`` where ``|y|^2 < 1`` (the next term is below 1e-30).
_SERIES_TERMS = 18


def remainder_bound(order: int, T: float, size: float) -> float:
    """``B_{order}`` of step 3: ``|D^order f| <= B`` over the whole ball, m/rad^order.

    Parameters
    ----------
    order : int
        ``K + 1``.
    T : float
        ``t |eps| |omega|``, rad per rad.
    size : float
        ``|r|``, m.
    """
    V = [T] + [2.0**j * T for j in range(2, order + 1)]
    Y_v, Y_t = _bell(V), _bell([T] * order)
    total = 0.0
    for i in range(order + 1):
        for k in range(order + 1 - i):
            j = order - i - k
            total += (
                math.factorial(order)
                / (math.factorial(i) * math.factorial(j) * math.factorial(k))
                * Y_v[i]
                * Y_t[k]
            )
    return size * total


def _bell(x: list[float]) -> list[float]:
    """Complete Bell polynomials ``Y_0..Y_n`` of ``x_1..x_n``: ``Y_{k+1} = sum_i C(k, i)
    Y_{k-i} x_{i+1}``."""
    Y = [1.0]
    for k in range(len(x)):
        Y.append(sum(math.comb(k, i) * Y[k - i] * x[i] for i in range(k + 1)))
    return Y


def _series_derivatives(shift: int) -> Callable[[np.ndarray, int], list[np.ndarray]]:
    """Derivatives of ``A`` (``shift = 1``) or ``B`` (``shift = 2``) of step 1 by their power
    series ``sum_q (-s)^q / (2 q + shift)!`` (used where ``s < 1``)."""
    coefficients = [(-1.0) ** q / math.factorial(2 * q + shift) for q in range(_SERIES_TERMS)]

    def derivatives(x: np.ndarray, order: int) -> list[np.ndarray]:
        out = []
        for k in range(order + 1):
            total = np.zeros_like(x)
            for q in range(_SERIES_TERMS - 1, k - 1, -1):  # Horner, small terms first
                total = total * x + coefficients[q] * math.perm(q, k)
            out.append(total)
        return out

    return derivatives


def _rotation_coefficients(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A(s), B(s))`` of step 1 for jets of one variable ``s = |y|^2``, ``(K + 1, ...)``:
    the series where the value is below 1, ``sqrt``, ``sin``, ``cos`` and ``1 / x`` elsewhere."""
    small = s[0] < 1.0
    A = np.empty_like(s)
    B = np.empty_like(s)
    if np.any(small):
        part = s[:, small]
        A[:, small] = jets.univariate_compose(part, _series_derivatives(1))
        B[:, small] = jets.univariate_compose(part, _series_derivatives(2))
    if not np.all(small):
        part = s[:, ~small]
        root = jets.univariate_compose(part, jets.sqrt_derivatives)
        sin = jets.univariate_compose(root, jets.sin_derivatives)
        cos = jets.univariate_compose(root, jets.cos_derivatives)
        inverse = jets.univariate_compose(root, jets.reciprocal_derivatives)
        A[:, ~small] = jets.univariate_product(sin, inverse)
        one_minus = -cos
        one_minus[0] += 1.0
        B[:, ~small] = jets.univariate_product(one_minus, jets.univariate_product(inverse, inverse))
    return A, B


def _cross(x: np.ndarray, y: np.ndarray, order: int) -> np.ndarray:
    """``x x y`` for jets of vectors ``(M, B, 3, N)``."""
    i, j = [1, 2, 0], [2, 0, 1]
    return jets.product(x[:, :, i], y[:, :, j], order) - jets.product(x[:, :, j], y[:, :, i], order)


def _initial_vectors(
    tangents: np.ndarray, Ro: np.ndarray, vectors: np.ndarray, order: int
) -> np.ndarray:
    """Jets of ``R0 b = Ro E(xi) b`` for constant body vectors ``b`` (rows of ``vectors``,
    (B, 3)), shape (M, B, 3, N) (step 1; ``|xi|^2 < 1``: the series of ``A`` and ``B``)."""
    xi = jets.variables(tangents, order)[:, None]  # (M, 1, 3, N)
    s = jets.product(xi, xi, order).sum(axis=2)  # (M, 1, N)
    A, B = jets.compose(s, [_series_derivatives(1), _series_derivatives(2)], order)
    b = np.asarray(vectors, float)[None, :, :, None]  # (1, B, 3, 1)
    i, j = [1, 2, 0], [2, 0, 1]
    xi_x_b = xi[:, :, i] * b[:, :, j] - xi[:, :, j] * b[:, :, i]  # linear in the jets
    xi_b = (xi * b).sum(axis=2)  # (M, B, N)
    turned = jets.product(xi, xi_b[:, :, None], order) - s[:, :, None] * b
    E = jets.product(A[:, :, None], xi_x_b, order) + jets.product(B[:, :, None], turned, order)
    E[0] += b[0]
    return np.einsum("ij,mbjn->mbin", Ro, E)


def taylor_coefficients(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    order: int = TAYLOR_ORDER,
) -> np.ndarray:
    """Jets of ``f`` (step 1) at every sample and time, coefficients ``(M, 3, N, T)``, m.

    Step 1 regrouped so that the time enters through functions of one scalar only: with
    ``theta~ = eps (m . omega)`` (so ``theta = t theta~``), ``v~ = omega - theta~ m`` (``v = t
    v~``) and ``|v~|^2 = |omega|^2 + (1 - 2 / eps) theta~^2`` (``m . omega = theta~ / eps``,
    ``|m| = 1``; ``|omega|^2`` when ``eps = 0``),

    ``f = sum_z sigma_z [z + t A(t^2 |v~|^2) v~ x z + t^2 B(t^2 |v~|^2) v~ x (v~ x z)]``

    over ``z = q, R0 (n x r), w = (n . r) m - q`` with ``sigma = 1, sin(theta), 1 - cos(theta)``.
    The 9 vector jets do not depend on time; their 9 factors are functions of ``theta~`` alone,
    expanded in ``P = theta~ - theta~(x_k)`` (one variable), and the powers ``P^l`` multiply the
    vectors once: each time is then a weighted sum (a batched matrix product).
    """
    a, c, n = symmetry(body)  # type: ignore[misc]
    eps = (a - c) / a
    omega = np.asarray(body.omega, float)
    r = np.asarray(grasp_point, float)
    K = order
    Ro = np.asarray(orientation_center, float)
    init = _initial_vectors(np.asarray(tangents, float), Ro, np.stack([n, r, np.cross(n, r)]), K)
    m, q, nr = init[:, 0], init[:, 1], init[:, 2]  # (M, 3, N)
    w = float(n @ r) * m - q
    theta = eps * np.einsum("min,i->mn", m, omega)  # theta~, (M, N)
    speed = -jets.product(theta[:, None], m, K)  # v~ = omega - theta~ m, (M, 3, N)
    speed[0] += omega[:, None]
    z = np.stack([q, nr, w], axis=1)  # (M, 3, 3, N)
    vb = np.broadcast_to(speed[:, None], z.shape)
    vz = _cross(vb, z, K)
    V = np.stack([z, vz, _cross(vb, vz, K)], axis=2).reshape(z.shape[0], 9, 3, -1)
    # Wn[:, :, :, l] = P^l V, written straight into the layout of the batched product below,
    # (N, M, 3, K + 1, 9) (a transpose of it afterwards cost three times the product).
    N, M = V.shape[-1], V.shape[0]
    Wn = np.empty((N, M, 3, K + 1, 9))
    Wn[:, :, :, 0] = np.transpose(V, (3, 0, 2, 1))
    rest = theta.copy()
    rest[0] = 0.0
    power = rest
    for p in range(1, K + 1):
        target = np.transpose(Wn[:, :, :, p], (1, 3, 2, 0))  # a view, (M, 9, 3, N)
        jets.product(power[:, None, None], V, K, low=p, out=target)
        if p < K:
            power = jets.product(power, rest, K, low=p)
    # The 9 factors as jets of one variable P, (N, K + 1, 9, T).
    gamma = _factors(np.asarray(times, float), theta[0], eps, omega, K)
    # f = sum_{l, g} gamma[:, l, g] Wn[:, :, :, l, g]: a batched matrix product.
    f = Wn.reshape(N, M * 3, (K + 1) * 9) @ gamma.reshape(N, (K + 1) * 9, -1)
    return np.moveaxis(f.reshape(N, M, 3, -1), 0, 2)


def _cross_constant_batch(w: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``w x y`` for a constant ``w`` (3,) and jets of vectors ``(M, B, 3, N)`` (linear)."""
    return np.einsum("ij,mbjn->mbin", so3._hat(w), y)


def _factors(
    times: np.ndarray, theta0: np.ndarray, eps: float, omega: np.ndarray, order: int
) -> np.ndarray:
    """The 9 factors of :func:`taylor_coefficients` as jets of ``P``, (N, K + 1, 9, T)."""
    K = order
    t = times[None, :]  # (1, T)
    kappa = 0.0 if eps == 0 else 1.0 - 2.0 / eps
    shape = (K + 1, len(theta0), len(times))
    th = np.zeros(shape)
    th[0] = theta0[:, None]
    if K >= 1:
        th[1] = 1.0
    phase = th * t  # theta = t theta~
    sin = jets.univariate_compose(phase, jets.sin_derivatives)
    one_minus_cos = -jets.univariate_compose(phase, jets.cos_derivatives)
    one_minus_cos[0] += 1.0
    speed = kappa * jets.univariate_product(th, th)  # |v~|^2
    speed[0] += omega @ omega
    A, B = _rotation_coefficients(speed * t**2)
    one = np.zeros(shape)
    one[0] = 1.0
    base = [one, A * t, B * t**2]
    factors = [jets.univariate_product(s, g) for s in (one, sin, one_minus_cos) for g in base]
    return np.ascontiguousarray(np.stack(factors, axis=2).transpose(1, 0, 2, 3))


def axisymmetric_pad(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    offsets: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    radii: tuple[float, float],
    chords: tuple[float, float],
    covering: tuple[float, float],
    boundary: tuple[np.ndarray, np.ndarray],
) -> ClosedFormPad:
    """The pad of an axisymmetric body's lifted set: :func:`taylor_pad` where it applies (the
    rate exact and in the world frame, ``|xi| < 1`` rad at every sample: step 1's expansion
    point), else :func:`~rgocp.reach.axisymmetric.closed_form_pad`. Arguments as the latter's.
    """
    if (
        body.omega_frame == "world"
        and radii[1] == 0
        and float(np.max(np.linalg.norm(tangents, axis=1))) < 1.0
    ):
        return taylor_pad(
            body,
            orientation_center,
            tangents,
            times,
            grasp_point,
            radius=radii[0],
            chord=chords[0],
            covering=covering[0],
            boundary=boundary[0],
        )
    return closed_form_pad(
        body,
        orientation_center,
        tangents,
        offsets,
        times,
        grasp_point,
        radii=radii,
        chords=chords,
        covering=covering,
        boundary=boundary,
    )


def taylor_pad(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    radius: float,
    chord: float,
    covering: float,
    boundary: np.ndarray,
    order: int = TAYLOR_ORDER,
) -> ClosedFormPad:
    """Certified second- and first-order pads (module docstring, steps 1 to 6).

    Parameters
    ----------
    body : RigidBody
        Axisymmetric (:func:`~rgocp.reach.axisymmetric.symmetry` not None), rate in the world
        frame, ``omega_radius = 0``.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    tangents : ndarray, shape (N, 3)
        Orientation samples ``xi_k``, rad (boundary and interior), ``|xi_k| < 1``.
    times : ndarray, shape (T,)
        s.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    radius, chord, covering : float
        ``rho``, the boundary samples' covering chord ``c`` and the covering radius ``delta`` of
        the whole ball, rad.
    boundary : ndarray of bool, shape (N,)
        Which samples lie on the sphere.
    order : int, optional
        ``K``, at least 2.

    Returns
    -------
    ClosedFormPad
        ``points`` the samples' grasp positions by the jets' values (the closed form of step
        1); ``rank_two`` all False (not used); ``hessian`` the largest ``2 C_k(c) / c^2`` over
        the boundary samples (a second-order remainder constant of every boundary segment up
        to the covering chord ``c``).
    """
    if body.omega_frame != "world" or body.omega_radius != 0:
        raise ValueError("taylor_pad needs an exact world-frame rate (omega_radius = 0)")
    if order < 2:
        raise ValueError(f"Expected `order` >= 2, got {order}.")
    a, c, _ = symmetry(body)  # type: ignore[misc]
    omega = np.asarray(body.omega, float)
    r = np.asarray(grasp_point, float)
    size = float(np.linalg.norm(r))
    times = np.asarray(times, float)
    tangents = np.asarray(tangents, float)
    on = np.asarray(boundary, bool)
    T_rate = times * abs((a - c) / a) * float(np.linalg.norm(omega))

    def bounds(subset: np.ndarray, K: int) -> tuple[np.ndarray, _Bounds]:
        points, S = _sample_bounds(body, orientation_center, tangents[subset], times, r, K, size)
        B = np.array([remainder_bound(K + 1, T, size) for T in T_rate]) * (1 + _ROUNDING[0])
        return points, _Bounds(S, B, K)

    # Step 6's boundary case at order K on the boundary samples.
    points = np.empty((len(tangents), len(times), 3))
    points[on], outer = bounds(on, order)
    cells = _cell_chords(tangents[on], radius, chord)[:, None]  # (Nb, 1)
    lam_c = outer.lipschitz(cells)  # (Nb, T)
    gradient = lam_c * cells**2 / (2 * radius)
    curved = outer.curvature(cells)
    k = np.argmax(gradient + curved, axis=0)
    cols = np.arange(len(times))
    boundary_case = gradient[k, cols] + curved[k, cols]
    # The interior case over all samples: the interior ones at order K - 1 first (half the
    # cost), again at order K only those that could exceed the boundary case; each sample's
    # bound is the smaller of its two (both hold).
    inner_order = max(2, order - 1)
    points[~on], inner = bounds(~on, inner_order)
    C_inner = inner.curvature(covering)
    first_inner = inner.lipschitz(covering)
    redo = np.any(C_inner > boundary_case, axis=1)
    if inner_order < order and np.any(redo):
        _, again = bounds(np.flatnonzero(~on)[redo], order)
        C_inner[redo] = np.minimum(C_inner[redo], again.curvature(covering))
        first_inner[redo] = np.minimum(first_inner[redo], again.lipschitz(covering))
    interior_case = np.maximum(
        C_inner.max(axis=0, initial=0.0), outer.curvature(covering).max(axis=0)
    )
    pad2 = np.maximum(boundary_case, interior_case)
    use_boundary = boundary_case >= interior_case
    grad_term = np.where(use_boundary, gradient[k, cols], 0.0)
    curv_term = np.where(use_boundary, curved[k, cols], interior_case)
    first = np.maximum(first_inner.max(axis=0, initial=0.0), outer.lipschitz(covering).max(axis=0))
    Ro = np.asarray(orientation_center, float)
    nominal = np.stack([_motion(body, Ro[None], omega[None], t).F[0] @ r for t in times])
    return ClosedFormPad(
        points,
        nominal,
        pad2,
        first * covering,
        grad_term,
        curv_term,
        lam_c.max(axis=0),
        (2 * outer.curvature(chord) / chord**2).max(axis=0),
        np.zeros(len(times), bool),
    )


def _cell_chords(boundary_tangents: np.ndarray, radius: float, chord: float) -> np.ndarray:
    """Per boundary sample, the largest chord from it to a point of its Voronoi cell on the
    sphere (step 6), at most the covering chord ``chord``, shape (Nb,), rad.

    Every point of the sphere lies in the cell of a nearest sample; a cell is geodesically
    convex and within a quarter circle of its sample, where the distance from the sample is
    convex along great circles, so its largest value is at a vertex of the cell
    (``scipy.spatial.SphericalVoronoi``, enlarged by ``1e-9`` of itself for rounding).
    """
    from scipy.spatial import SphericalVoronoi

    unit = boundary_tangents / radius
    try:
        voronoi = SphericalVoronoi(unit, threshold=1e-9)
    except ValueError:  # duplicate or too few samples: the covering chord for all
        return np.full(len(unit), chord)
    out = np.empty(len(unit))
    for k, region in enumerate(voronoi.regions):
        out[k] = np.linalg.norm(voronoi.vertices[region] - unit[k], axis=1).max()
    if out.max() >= np.sqrt(2.0):  # a cell beyond a quarter circle: the vertex argument fails
        return np.full(len(unit), chord)
    return np.minimum(radius * out * (1 + 1e-9), chord)


class _Bounds(NamedTuple):
    """``S_j`` (K, n, T) and ``B_{K+1}`` (T,) of a set of samples at order ``K``."""

    S: np.ndarray
    B: np.ndarray
    K: int

    def lipschitz(self, length: float) -> np.ndarray:
        """``Lambda(l)`` of step 5, (n, T)."""
        S, K = self.S, self.K
        terms = sum(j * S[j - 1] * length ** (j - 1) for j in range(2, K + 1))
        return S[0] + terms + self.B * length**K / math.factorial(K)

    def curvature(self, length: float) -> np.ndarray:
        """``C(l)`` of step 4, (n, T)."""
        S, K = self.S, self.K
        terms = sum((j - 1) * S[j - 1] * length**j for j in range(2, K + 1))
        return terms + (K + 2) * self.B * length ** (K + 1) / math.factorial(K + 1)


def _sample_bounds(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
    order: int,
    size: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The samples' grasp positions (n, T, 3) and ``S_1 .. S_K`` (K, n, T), in chunks (the
    jets of 1000 samples at order 4 are 0.2 GB)."""
    point_parts, bound_parts = [], []
    for start in range(0, len(tangents), _CHUNK):
        part = taylor_coefficients(
            body, orientation_center, tangents[start : start + _CHUNK], times, r, order
        )
        point_parts.append(np.moveaxis(part[0], 0, -1))
        bound_parts.append(_derivative_bounds(part, order, size))
    if not point_parts:
        return np.empty((0, len(times), 3)), np.empty((order, 0, len(times)))
    return np.concatenate(point_parts), np.concatenate(bound_parts, axis=1)


def _derivative_bounds(coefficients: np.ndarray, order: int, size: float) -> np.ndarray:
    """``S_1 .. S_K`` of step 2 at every sample and time, (K, N, T), with the rounding margin."""
    jacobian = np.moveaxis(coefficients[1:4], 0, 1)  # (3, 3, N, T): d f_i / d u_l
    S = [largest_of_components(np.ascontiguousarray(jacobian))]
    S += [np.sqrt(jets.homogeneous_bound(coefficients, j, order)) for j in range(2, order + 1)]
    return np.stack(S) * (1 + _ROUNDING[0]) + _ROUNDING[1] * size
