r"""Lower bounds of what the chaser's uncertainty must cost: the harness's check of the loop's.

The loop tightens every limit by ``U_c`` and pads a committing plan's target set by ``pi``
(:mod:`~rgocp.online.uncertainty`, steps 4 to 7). A Monte Carlo run only meets the errors and
disturbances it draws, so a tightening or pad too small by a third can pass every run. This
module computes, without that module's sub-grid, tents or operator norms, what each of them
must at least be: the support of the true deviation that the bound claims to cover, evaluated
at points and in directions, which can only give less than the sup. A bound of the loop below
its floor is then wrong for certain, whatever the runs drew.

Model as in :mod:`~rgocp.online.uncertainty`: ``x' = A x + B u + E w``, ``|w|_2 <= w_max``
(``E`` the velocity columns of the identity), the state known at each measurement to
``|e_p| <= eps_p``, ``|e_v| <= eps_v``; ``Phi(t) = e^{A t}``; information of age ``a``.

1. **Supports are sums of norms.** For a row block ``L`` and a unit direction ``d`` the sup
   over the error ball of ``d.L Phi(t) e`` is ``eps_p |(L Phi(t))_p^T d| + eps_v |(L
   Phi(t))_v^T d|`` (Cauchy-Schwarz on each block, attained), and over the disturbances of
   ``d.int_{t_0}^{t_1} L Phi(r) E w`` it is ``w_max int |E^T Phi(r)^T L^T d| dr``.
2. **The integral from below, exactly.** On pieces ``[r_j, r_{j+1}]`` of any partition,
   ``int |v| >= sum_j |int_piece v|`` (the triangle inequality), and ``int_piece L Phi(r) E dr
   = L Phi(r_j) Psi(r_{j+1} - r_j)`` with ``Psi(s) = int_0^s Phi E`` the top-right block of
   ``expm([[A, E], [0, 0]] s)``: no quadrature error, only rounding.
3. **The tightening's floor** for component ``c`` of a plan made from information of age ``a``
   with ``h`` s to go: the limit must hold at every ``tau`` in ``[0, h]`` for the worst state
   error and disturbance, whose deviation in ``c`` reaches ``g_c(a + tau) + D_c(a + tau)``
   (step 1 with ``L = e_c^T``; the disturbance acting since the information's time). The
   floor is the largest of these over ``tau`` at :data:`FLOOR_POINTS` points per interval and
   at ``h``, with ``D_c`` from below (step 2): at most the sup, so at most any sound ``U_c``
   (a committing plan's ``U^c`` covers the plan's own needs too, uncertainty step 7).
4. **The pad's floor** for a committing plan of ``n`` steps re-planned ``P`` steps on (``m =
   n - P``): with a next measurement received fresh (one of the cases the pad must cover,
   uncertainty steps 6 and 7a with ``a' = 0``), the tail's reach at ``T_f`` moves by ``P
   Phi(m dt) [Phi(a + P dt) e + int_0^{a + P dt} Phi(a + P dt - s) E w ds - e']``, whose
   support in ``d`` is ``S(d) = eps-terms of P Phi(h + a) + eps-terms of P Phi(m dt) + w_max
   int_{m dt}^{h + a} |E^T Phi(r)^T P^T d| dr`` (step 1; ``e``, ``e'`` and ``w``
   independent). The largest move is ``max_d S(d)``; the floor is the largest ``S`` over
   :data:`DIRECTIONS` directions on the sphere and the top singular directions of the four
   blocks, the integral from below by step 2.

Where it fails: nowhere as a lower bound (it only drops parts of sups); it is loose where the
sup's direction is not among those tried, and in step 3 where the worst time falls between
the points. For the double integrator every block is a multiple of the identity, the
directions do not matter and the floors are the loop's bounds to within the sub-grid tents'
and buckets' allowances; on HCW the loop's sums of operator norms exceed them.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

__all__ = ["DIRECTIONS", "FLOOR_POINTS", "ChaserFloors"]

#: Directions on the unit sphere tried for the pad's floor (step 4), besides the blocks' own.
DIRECTIONS = 400

#: Points per control interval at which the tightening's floor is evaluated (step 3).
FLOOR_POINTS = 8


def _sphere(k: int) -> np.ndarray:
    """``k`` unit vectors spread over the sphere (a Fibonacci lattice), shape (k, 3)."""
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    phi = np.pi * (1.0 + 5**0.5) * i
    r = np.sqrt(1.0 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class ChaserFloors:
    """Floors of the loop's tightenings and pads (module docstring).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Continuous-time state matrix.
    positions, velocities : array_like of int, shape (3,)
        Position and velocity components (the disturbance enters the velocities).
    dt : float
        Control interval, s.
    eps_position, eps_velocity, w_max : float
        The bounds (m, m/s, m/s^2).
    """

    def __init__(self, A, positions, velocities, dt, eps_position, eps_velocity, w_max):
        self.A = np.asarray(A, dtype=float)
        self.pos = np.asarray(positions, dtype=int)
        self.vel = np.asarray(velocities, dtype=int)
        self.dt = float(dt)
        self.eps_p, self.eps_v, self.w = float(eps_position), float(eps_velocity), float(w_max)
        n = self.A.shape[0]
        self._block = np.zeros((n + len(self.vel), n + len(self.vel)))
        self._block[:n, :n] = self.A
        self._block[self.vel, n + np.arange(len(self.vel))] = 1.0
        self._known: dict[tuple[str, int, int, float], object] = {}  # a run's plans repeat

    def _cached(self, kind: str, n: int, P: int, age: float, compute):
        key = (kind, int(n), int(P), float(age))
        if key not in self._known:
            self._known[key] = compute()
        return self._known[key]

    def _phi(self, t: float) -> np.ndarray:
        return expm(self.A * t)

    def _psi(self, s: float) -> np.ndarray:
        """``Psi(s) = int_0^s Phi(r) E dr``, shape (n, 3) (step 2)."""
        n = self.A.shape[0]
        return expm(self._block * s)[:n, n:]

    def _pieces(self, t0: float, t1: float, count: int | None = None):
        """``Phi(r_j)`` at the pieces' starts and ``int_piece Phi(r) E dr`` over ``count``
        equal pieces of ``[t0, t1]`` (by default at most ``dt / FLOOR_POINTS`` long), shapes
        (count + 1, n, n) (the end included) and (count, n, 3) (step 2)."""
        n = self.A.shape[0]
        if count is None:
            count = int(np.ceil((t1 - t0) / self.dt * FLOOR_POINTS - 1e-9))
        if t1 <= t0 or count <= 0:
            return self._phi(t0)[None], np.zeros((0, n, len(self.vel)))
        q = (t1 - t0) / count
        step, psi = self._phi(q), self._psi(q)
        flows = np.empty((count + 1, n, n))
        flows[0] = self._phi(t0)
        for j in range(count):
            flows[j + 1] = flows[j] @ step
        return flows, flows[:-1] @ psi

    def _error_support(self, M: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``eps_p |M_p^T d| + eps_v |M_v^T d|`` (step 1) for rows ``d`` (k, r) of ``M``
        (..., r, n), shape (..., k)."""
        return self.eps_p * np.linalg.norm(d @ M[..., self.pos], axis=-1) + self.eps_v * (
            np.linalg.norm(d @ M[..., self.vel], axis=-1)
        )

    def tightening(self, n: int, age: float) -> np.ndarray:
        """Floor of ``U_c`` per component (n_state,) for a plan of ``n`` steps from
        information ``age`` s old (step 3)."""
        return self._cached("U", n, 0, age, lambda: self._tightening(n, age))

    def _tightening(self, n: int, age: float) -> np.ndarray:
        _, before = self._pieces(0.0, age)
        # Pieces of dt / FLOOR_POINTS from the plan's start: their ends are the points tried.
        flows, after = self._pieces(age, age + n * self.dt, n * FLOOR_POINTS)
        spans = np.linalg.norm(after, axis=2)  # |e_c^T int_piece Phi E|, (pieces, n)
        D = self.w * (
            np.linalg.norm(before, axis=2).sum(axis=0)
            + np.concatenate([np.zeros((1, spans.shape[1])), np.cumsum(spans, axis=0)])
        )
        g = self._error_support(flows, np.eye(self.A.shape[0]))  # rows e_c^T Phi, (T, n)
        return (g + D).max(axis=0)

    def pad(self, n: int, P: int, age: float) -> float:
        """Floor of ``pi`` for a committing plan of ``n`` steps re-planned ``P`` steps on, from
        information ``age`` s old, m (step 4); 0 for a final plan (``P = 0``)."""
        if P <= 0 or P >= n:
            return 0.0
        return self._cached("pad", n, P, age, lambda: self._pad(n, P, age))

    def _pad(self, n: int, P: int, age: float) -> float:
        h, m = n * self.dt, (n - P) * self.dt
        first = self._phi(h + age)[self.pos]
        second = self._phi(m)[self.pos]
        blocks = [M[:, cols] for M in (first, second) for cols in (self.pos, self.vel)]
        tops = [np.linalg.svd(b)[0][:, 0] for b in blocks]
        d = np.vstack([_sphere(DIRECTIONS), *tops])
        moves = self._pieces(m, h + age)[1][:, self.pos]  # (pieces, 3, 3)
        drift = np.linalg.norm(np.einsum("kp,jpw->kjw", d, moves), axis=2).sum(axis=1)
        support = self._error_support(first, d) + self._error_support(second, d)
        return float(np.max(support + self.w * drift))
