r"""Reachable temporal coverage (RTC) between consecutive samples (paper section V).

A trajectory whose speed never exceeds ``L`` and which passes through ``x_i`` at ``t_i`` and
``x_{i+1}`` at ``t_{i+1} = t_i + dt`` stays, in between, in

.. math:: \mathcal{E}_i = \{x : |x - x_i| + |x - x_{i+1}| \le L\, dt\}

(paper eqs. TimeBoundEllipsoid and LocusEllipse), the spheroid with those foci and semi-major
``a = L dt / 2``. Padded by the sampling error ``eps`` (eq. paddedEllipsoid) and convexified over
the samples, it gives the RTC ``R_i = H(U_k E_{i,k} + B(eps))`` (eq. ReachableTimeCovering_i),
which bounds every trajectory of the set between the two sample times.

For a double integrator with speed at most ``v_sup`` at the samples and acceleration at most
``a_sup``, ``|v(t)| <= v_sup + a_sup min(t - t_i, t_{i+1} - t) <= v_sup + a_sup dt / 2``, which is
the paper's ``L = v_sup + dt/2 a_sup``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..errors import InvalidInputError
from ..geometry.covers import sphere_cover
from ..geometry.sets import ConvexSet, Ellipsoid, Polytope

__all__ = ["TemporalCoverage", "speed_bound", "temporal_coverage"]


def speed_bound(v_sup: float, a_sup: float, dt: float) -> float:
    """The paper's Lipschitz bound ``L = v_sup + dt a_sup / 2`` of a trajectory, m/s.

    Parameters
    ----------
    v_sup : float
        Speed bound at the sample times, m/s (a 2-norm).
    a_sup : float
        Acceleration bound between samples, m/s^2 (a 2-norm).
    dt : float
        Sample interval, s.
    """
    v_sup = as_positive_float(v_sup, "v_sup", allow_zero=True)
    a_sup = as_positive_float(a_sup, "a_sup", allow_zero=True)
    dt = as_positive_float(dt, "dt")
    return v_sup + 0.5 * dt * a_sup


@dataclass(frozen=True)
class TemporalCoverage:
    """The padded RTC ellipsoids of ``M`` sampled trajectories over ``N`` intervals.

    Attributes
    ----------
    centers : ndarray, shape (M, N, d)
        Ellipsoid centres ``(x_i + x_{i+1}) / 2``, m.
    half_chords : ndarray, shape (M, N, d)
        Half the focal vectors ``(x_{i+1} - x_i) / 2``, m.
    semi_major : float
        ``a = L dt / 2``, m.
    pad : ndarray, shape (N,)
        Padding ``eps`` of each interval (the larger of its two end values), m.
    speed : float
        The speed bound ``L``, m/s.
    """

    centers: np.ndarray
    half_chords: np.ndarray
    semi_major: float
    pad: np.ndarray
    speed: float

    def ellipsoid(self, sample: int, interval: int) -> ConvexSet:
        """The padded ellipsoid of trajectory ``sample`` over interval ``interval``."""
        c = self.centers[sample, interval]
        h = self.half_chords[sample, interval]
        base = Ellipsoid.from_foci(c - h, c + h, self.semi_major)
        pad = float(self.pad[interval])
        return base.padded(pad) if pad > 0 else base

    def support(self, directions: object) -> np.ndarray:
        """Support function of each interval's RTC in unit-normalised directions.

        ``h_i(p) = max_k [p.c_{i,k} + sqrt(a^2 - |d_perp|^2)] + eps_i`` with ``d_perp`` the part
        of the half chord normal to ``p``.

        Parameters
        ----------
        directions : array_like, shape (D, d)
            Directions, normalised here to unit length.

        Returns
        -------
        ndarray, shape (N, D)
        """
        p = as_finite_array(directions, "directions", (None, self.centers.shape[-1]))
        norms = np.linalg.norm(p, axis=1)
        if np.any(norms == 0):
            raise InvalidInputError("Expected `directions` to be non-zero vectors.")
        p = p / norms[:, None]
        along = np.einsum("mnd,kd->mnk", self.centers, p)
        chord_along = np.einsum("mnd,kd->mnk", self.half_chords, p)
        chord_sq = np.sum(self.half_chords**2, axis=-1)[..., None]
        normal_sq = np.clip(chord_sq - chord_along**2, 0.0, None)
        width = np.sqrt(np.clip(self.semi_major**2 - normal_sq, 0.0, None))
        return np.max(along + width, axis=0) + self.pad[:, None]

    def hull(self, interval: int, directions: int = 64) -> Polytope:
        """An outer polytope of one interval's RTC, for plotting.

        The intersection of the supporting halfspaces in the directions of
        ``sphere_cover(directions)`` (d = 3) or of a regular polygon (d = 2): it contains the
        RTC, and tends to it as ``directions`` grows.
        """
        count = as_positive_int(directions, "directions", minimum=4)
        dim = self.centers.shape[-1]
        if dim == 3:
            normals = sphere_cover(count)[0]
        elif dim == 2:
            angle = 2 * np.pi * np.arange(count) / count
            normals = np.column_stack([np.cos(angle), np.sin(angle)])
        else:
            raise InvalidInputError(f"Expected a 2-D or 3-D coverage for `hull`, got {dim}-D.")
        return Polytope.from_halfspaces(normals, self.support(normals)[interval])


def temporal_coverage(
    positions: object,
    dt: float,
    speed: float,
    pad: object = 0.0,
    *,
    rtol: float = 1e-9,
) -> TemporalCoverage:
    """Build the RTC of sampled trajectories.

    Parameters
    ----------
    positions : array_like, shape (M, N+1, d) or (N+1, d)
        Sampled positions of M trajectories at the N+1 sample times, m.
    dt : float
        Sample interval, s.
    speed : float
        Speed bound ``L`` between samples, m/s (see :func:`speed_bound`).
    pad : float or array_like, shape (N+1,)
        Sampling error ``eps`` at each sample time, m; an interval takes the larger of its ends.
        The reachable-set error of a linear system grows monotonically between samples for the
        double integrator; for other systems pass a bound valid over each whole interval.
    rtol : float, optional
        Relative slack when checking ``|x_{i+1} - x_i| <= L dt`` against rounding.

    Raises
    ------
    InvalidInputError
        When two consecutive samples are farther apart than ``L dt``: no trajectory with that
        speed bound can join them, so the bound is wrong for these samples.
    """
    x = as_finite_array(positions, "positions")
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3 or x.shape[1] < 2:
        raise InvalidInputError(
            "Expected `positions` to have shape (M, N+1, d) with N >= 1, got "
            f"{np.shape(positions)}."
        )
    dt = as_positive_float(dt, "dt")
    speed = as_positive_float(speed, "speed")
    steps = x.shape[1] - 1
    eps = np.broadcast_to(as_finite_array(pad, "pad"), (steps + 1,))
    if np.any(eps < 0):
        raise InvalidInputError("Expected `pad` to be >= 0.")
    half = 0.5 * np.diff(x, axis=1)
    semi_major = 0.5 * speed * dt
    gap = np.linalg.norm(half, axis=-1)
    worst = np.unravel_index(np.argmax(gap), gap.shape)
    if gap[worst] > semi_major * (1 + rtol):
        raise InvalidInputError(
            f"Samples {worst[1]} and {worst[1] + 1} of trajectory {worst[0]} are "
            f"{2 * gap[worst]:.6g} m apart, more than speed * dt = {2 * semi_major:.6g} m: the "
            "speed bound `speed` does not hold for these samples."
        )
    # Gaps accepted within rounding must still be covered: never a semi-major below a half gap.
    semi_major = max(semi_major, float(gap[worst]))
    return TemporalCoverage(
        centers=x[:, :-1] + half,
        half_chords=half,
        semi_major=semi_major,
        pad=np.maximum(eps[:-1], eps[1:]).copy(),
        speed=speed,
    )
