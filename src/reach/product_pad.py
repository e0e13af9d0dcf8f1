r"""The second-order pad over a product of an orientation ball and a rate ball, from local bounds.

Shared by the certified pads that follow each sample's motion
(:mod:`~rgocp.reach.axisymmetric`, :mod:`~rgocp.reach.local_bounds`): they differ in how they
bound the derivatives of the grasp map ``f(x) = R(t; x) r`` near a sample, not in how those
bounds become a pad. The argument (steps 5 to 7 of :mod:`~rgocp.reach.axisymmetric`, restated):

Inputs ``x = (xi, d)`` in the product of the closed balls ``|xi| <= rho``,
``|d| <= omega_radius`` (block ``d`` absent without rate uncertainty). A *segment bound*
for block lengths ``l = (l_xi, l_d)`` gives, for every sample ``x_k`` and every ``x`` with
``|x_alpha - x_k,alpha| <= l_alpha``:

- ``q_alpha >= |Q_alpha(x)|``, ``Q`` the spatial Jacobian (``d_u R = hat(Q u) R``);
- ``Lambda_alpha >= |D_alpha f(x)|``;
- ``K_{beta alpha}`` with ``|Xs(x)[v, v]| <= sum_{beta alpha} K_{beta alpha} |v_beta|
  |v_alpha|``, ``Xs[u, v] = d_u (Q v)`` (its symmetric part is what matters);
- ``floor <= sigma_min(Q_xi(x))``.

Then ``|D^2 f(x)[v, v]| <= |r| (|Xs[v, v]| + |Q v|^2)`` (``D^2 f[v, v] = hat(Xs[v, v]) F r +
hat(Q v)^2 F r``), and:

1. **The maximiser.** For a unit ``a`` let ``x*`` maximise ``phi = a.f`` over the product
   (compact). The two constraints act on separate blocks and are qualified where active, so per
   block ``grad_alpha phi(x*) = lambda_alpha x*_alpha / r_alpha`` with ``lambda_alpha >= 0``, zero
   unless ``|x*_alpha| = r_alpha``, and ``lambda_alpha <= Lambda_alpha``.
2. **One sample per case.** In a block with ``lambda_alpha > 0`` take the boundary sample of
   that block within the covering chord ``c_alpha`` (both on the sphere: ``grad_alpha phi .
   v_alpha = -lambda_alpha |v_alpha|^2 / (2 r_alpha)``); with ``lambda_alpha = 0`` any sample
   within the covering radius ``delta_alpha``. The cover is the full product, so the pair exists,
   and Taylor's formula on the segment gives

   .. math:: \phi(x_k) \ge \phi(x^*) - \sum_\alpha [\lambda_\alpha > 0]
             \frac{\Lambda_\alpha l_\alpha^2}{2 r_\alpha}
             - \frac{|r|}{2}\Big(\sum_{\alpha\beta} K_{\beta\alpha} l_\beta l_\alpha
             + \big(\textstyle\sum_\alpha q_\alpha l_\alpha\big)^2\Big).

   The sample is unknown, so each case takes the largest value over the samples that can serve
   it, and the pad is the largest case: ``max_k a.p_k >= h_truth(a) - pad`` for every ``a``.
   With one block (``has_rate`` false) a second bound of the boundary case may be given
   (``boundary_miss``, e.g. :mod:`~rgocp.reach.rate_curvature`'s): the case takes the smaller
   of the two (both bound the same case).
3. **Rank two.** Where ``floor > 0`` at every sample for the covering radii, ``Q_xi`` is
   invertible wherever ``lambda_xi = 0`` can occur, so ``a`` is normal to the grasp sphere at
   ``p*`` and that case's miss is ``(sum_alpha Lambda_alpha delta_alpha)^2 / (2 |r|)``
   (:mod:`~rgocp.reach.lifted`, step 6): it replaces the cases with ``lambda_xi = 0``.
4. **First order:** ``|f(x) - f(x_k)| <= sum_alpha Lambda_alpha delta_alpha``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ["PadCases", "SegmentBounds", "worst_case"]


class SegmentBounds(NamedTuple):
    """Bounds near every sample for one pair of block lengths (see the module docstring)."""

    K: np.ndarray  # (k, 2, 2), K[k, beta, alpha]
    q: np.ndarray  # (k, 2)
    lam: np.ndarray  # (k, 2)
    floor: np.ndarray  # (k,)


class PadCases(NamedTuple):
    """The pads of one time (m): second order and its two parts, first order, and constants."""

    pad_second: float
    gradient_term: float
    curvature_term: float
    pad_first: float
    lipschitz: float  # largest Lambda_xi on the boundary segments, m/rad
    hessian: float  # largest |r| (K_xixi + q_xi^2) on the boundary segments, m/rad^2
    rank_two: bool


def worst_case(
    segment: Callable[[np.ndarray], SegmentBounds],
    on_xi: np.ndarray,
    on_d: np.ndarray,
    *,
    has_rate: bool,
    radii: tuple[float, float],
    chords: tuple[float, float],
    covering: tuple[float, float],
    size: float,
    boundary_miss: float | None = None,
) -> PadCases:
    """Steps 1 to 4 of the module docstring at one time.

    Parameters
    ----------
    segment : callable
        ``segment(lengths)``, ``lengths`` shape (2,) (rad, rad/s), returns the
        :class:`SegmentBounds` of every sample for segments of those block lengths.
    on_xi, on_d : ndarray of bool, shape (k,)
        Which samples lie on the orientation sphere, on the rate sphere.
    has_rate : bool
        Whether there is a rate block.
    radii, chords, covering : (float, float)
        ``(rho, omega_radius)``, the boundary covering chords and the whole balls' covering
        radii per block.
    size : float
        ``|r|``, m.
    boundary_miss : float, optional
        Another bound of the boundary case, m (one block only; step 2).

    Returns
    -------
    PadCases
    """
    r_block = np.array([radii[0], radii[1] if has_rate else 1.0])
    cases = []
    for case_x in (True, False):
        for case_d in (True, False) if has_rate else (False,):
            lengths = np.array(
                [
                    chords[0] if case_x else covering[0],
                    (chords[1] if case_d else covering[1]) if has_rate else 0.0,
                ]
            )
            use = (on_xi if case_x else True) & (on_d if case_d else True)
            use = np.broadcast_to(use, on_xi.shape)
            b = segment(lengths)
            K, q, lam = b.K[use], b.q[use], b.lam[use]
            flags = np.array([case_x, case_d and has_rate], float)
            # Only the blocks of this case (an infinite bound elsewhere must not become NaN).
            gradient = np.where(flags > 0, lam * lengths**2 / (2 * r_block), 0.0).sum(axis=1)
            quadratic = np.einsum("b,kba,a->k", lengths, K, lengths)
            curvature = 0.5 * size * (quadratic + (q @ lengths) ** 2)
            k = int(np.argmax(gradient + curvature))
            case = (gradient[k] + curvature[k], gradient[k], curvature[k], case_x, lam, K, q)
            if case_x and not has_rate and boundary_miss is not None and boundary_miss < case[0]:
                case = (boundary_miss, 0.0, boundary_miss, case_x, lam, K, q)
            cases.append(case)
    lengths = np.array([covering[0], covering[1] if has_rate else 0.0])
    b = segment(lengths)
    rank_two = bool(np.all(b.floor > 0))
    first = float((b.lam @ lengths).max())
    if rank_two:
        cases = [case for case in cases if case[3]]
        cases.append((first**2 / (2 * size), 0.0, first**2 / (2 * size), False, b.lam, b.K, b.q))
    best = max(cases, key=lambda case: case[0])
    bx = next(case for case in cases if case[3])
    return PadCases(
        pad_second=float(best[0]),
        gradient_term=float(best[1]),
        curvature_term=float(best[2]),
        pad_first=first,
        lipschitz=float(bx[4][:, 0].max()),
        hessian=float(size * (bx[5][:, 0, 0] + bx[6][:, 0] ** 2).max()),
        rank_two=rank_two,
    )
