r"""The chaser's own uncertainty: a bounded disturbance and a measured state, and what they cost.

Model (the assumptions every bound below needs). The chaser is linear and time-invariant,

.. math:: \dot x = A x + B u + E w, \qquad |w(t)|_2 \le w_{max} \text{ for almost every } t,

``E`` the columns of the identity at the velocity components (``w`` is an additive
acceleration: thruster error, unmodelled forces, in m/s^2), ``w`` measurable and otherwise
arbitrary (it may depend on anything, the state included). At every measurement time the
chaser's state ``x`` is known through a measurement ``x_m`` with ``e = x - x_m`` in

.. math:: X_0 = \{e : |e_p|_2 \le \varepsilon_p,\ |e_v|_2 \le \varepsilon_v\}

(``e_p`` the position components, ``e_v`` the velocity ones). The controls are open loop
between measurements (piecewise constant, as planned). Notation: ``Phi(t) = e^{A t}``; ``P``
the position rows; a plan made at time ``t_k`` for ``n`` remaining steps, ``h = n dt``.

1. **Deviation.** The true trajectory from ``x_k = x_m + e`` is the nominal one from ``x_m``
   plus ``Phi(tau) e + int_0^tau Phi(tau - s) E w(t_k + s) ds`` (linearity, variation of
   constants); the control set's offsets add on top as in :mod:`rgocp.ocp.control_set`.
2. **Per-component worst case, exactly.** For a component ``c`` the sup over ``X_0`` of
   ``e_c.Phi(tau) e`` is ``g_c(tau) = eps_p |P Phi(tau)^T e_c| + eps_v |V Phi(tau)^T e_c|``
   (Cauchy-Schwarz on each block, attained), and the sup over admissible ``w`` of
   ``e_c.int_0^tau Phi(tau - s) E w ds`` is ``D_c(tau) = w_max int_0^tau f_c(r) dr`` with
   ``f_c(r) = |E^T Phi(r)^T e_c|``, attained by the bang-bang disturbance ``w(s) = w_max
   E^T Phi(tau - s)^T e_c / f_c(tau - s)`` (pointwise Cauchy-Schwarz under the integral): the
   support functions of the two reach sets in the direction ``e_c``. ``e`` and ``w`` are
   independent, so the worst of the sum is ``g_c + D_c``.
3. **Between samples.** ``D_c`` is a zero-start convolution bound of a non-negative integrand,
   so it is non-decreasing in ``tau``: its sup over an interval is its value at the interval's
   end, and its sup over the horizon is ``D_c(h)``. ``g_c`` need not be monotone (HCW). On a
   sub-grid piece ``[a, a + q]``, ``d/dr e_c^T Phi(r) = e_c^T A Phi(a) Phi(r - a)`` has norm at
   most ``l_c(a) = |e_c^T A Phi(a)| e^{|A| q}`` (``|Phi(s)| <= e^{|A| s}``), so ``g_c`` is
   Lipschitz there with ``(eps_p + eps_v) l_c(a)`` and its sup on the piece is at most the
   larger end value plus ``L q / 2`` (the tent between two points): ``ghat_c(n)``, the largest
   over the pieces. The integral of ``D_c`` is bounded from above the same way: ``f_c`` is
   Lipschitz on the piece with ``l = l_c(a)``, so ``f`` lies under the lower of the two tents
   ``f(a) + l (r - a)`` and ``f(a + q) + l (a + q - r)``, which exceeds the chord by a tent of
   area ``(l^2 q^2 - (f(a + q) - f(a))^2) / (4 l) <= l q^2 / 4``: ``int f <= q (f(a) + f(a +
   q)) / 2 + l_c(a) q^2 / 4`` (:attr:`ChaserBounds.D`, cumulative). For the double
   integrator's velocities ``e_c^T A = 0``: every bound here is exact.
4. **Limits of a final plan** (the offset is chosen now, no later re-plan needs it): every
   limit ``e_c.x <= b`` tightened by ``U^f_c(n) = ghat_c(n) + D_c(h)`` holds for every state
   consistent with the measurement and every disturbance, at every time of the remaining
   horizon (steps 2-3, the program's own rows certifying the nominal and the offsets between
   samples: :mod:`rgocp.ocp.between_samples`).
5. **Limits of a committing plan** (re-planned at the next measurement, ``P`` steps on). At the
   next measurement the measured state ``x_m'`` differs from the plan's prediction by
   ``Phi(P dt) e + int_0^{P dt} Phi(P dt - s) E w ds - e'`` (``e'`` the new error), so the
   plan's tail rolled out from ``x_m'`` moves, at ``tau'`` after it, by at most
   ``g_c(P dt + tau') + g_c(tau') + (D_c(P dt + tau') - D_c(tau'))`` in component ``c``. The
   committing plan is tightened by ``U^c_c(n) = ghat_c(n) + 2 ghat_c(n - P) + D_c((n-P) dt) +
   Delta_c(n)``, ``Delta_c(n)`` a bound of ``D_c(tau + P dt) - D_c(tau)`` over ``tau <= (n -
   P) dt`` (sub-grid: the increment over a window is at most the cumulative bound's over the
   pieces that cover it, one piece more than the window). It is sound (``U^c >= ghat_c(n) +
   D_c(h)``: ``D_c(h) - D_c((n-P)dt) <= Delta_c(n)``) and it leaves room for the move plus the
   final plan's own tightening:
   ``U^c_c(n) >= shift + U^f_c(n - P)`` (the recursive-feasibility step of
   :mod:`~rgocp.online.loop`). In the program ``v_max`` becomes ``v_max - U / (1 - tau)``
   (``tau`` the certificate margin, which scales that whole row), so the margin never eats
   into that room; a state bound ``b`` becomes ``b - U`` (its margin is absolute, ``tau
   max(1, |b|)``, and moves by at most ``tau U`` with it). The room is per component, so the
   velocity limit must be too where the components' ``U`` differ (HCW): one scalar ``v_max``
   tightened by the largest component's ``U`` leaves ``max U^c(n) - max U^f(n - P)``, which
   can fall below one component's shift (measured: -1.4e-4 m/s at ``n = 0.05``, ``dt = 1`` s,
   ``P = 1``). The loop then tightens ``v_max`` by the smallest ``U`` and adds, per velocity
   component ``c``, the state rows ``|v_c| <= v_max - U_c``: at the samples and the sub-grid
   points each component's row moves by at most its shift and meets the next final
   program's, ``v_max - U^f_c(n - P)``; the margins ``tau max(1, |b|)`` of the two rows are
   both ``tau`` while ``v_max - U <= 1`` m/s (the paper's ``v_max`` is 0.25 m/s), so the room
   is exact there. Between samples (components that bend within an interval) the rows carry
   a curvature allowance, which the loop makes the same in every program
   (:mod:`~rgocp.online.loop`, step 4), so the room is the same there too.
6. **Reach.** A final plan made from ``x_m`` lands at the planned point plus
   ``P Phi(h) e + int P Phi(h - s) E w ds``, of norm at most ``rho_0(h) + W(h)`` with
   ``rho_0(h) = eps_p |P Phi(h) P^T| + eps_v |P Phi(h) V^T|`` and ``W(h) = w_max int_0^h |P
   Phi(r) E| dr`` (operator norms; upper-bounded like ``D``, with ``|P A Phi(a)| e^{|A| q}``
   on each piece): :meth:`ChaserBounds.tolerance`,
   the chaser's part of the final miss. A committing plan is re-planned from ``x_m'``, where
   its reach has moved (step 5 in position at ``T_f``) by at most ``pi(n) = rho_0(h) +
   rho_0(h - P dt) + W(h) - W(h - P dt)``: the plan certifies the target set padded by
   ``pi(n)`` (:meth:`ChaserBounds.pad`), so that its tail still reaches the unpadded set from
   whatever the next measurement says; its nominal endpoint box is tightened by ``pi(n)``
   alike.

The price. The program's rows take each tightening as one value over the remaining horizon (its
sup, the end value for the monotone parts), not per step: that is what the recursive step of
step 5 needs (the rows of one re-plan must cover the next one's, shifted by a period), and it
keeps the program's structure (a tightened ``v_max``, state bounds and ``delta_nom``, passed in
as the problem's own limits). The per-step supports are exact; the rows give up, early in the
horizon, what only the end needs: on the paper's problem with ``w_max = 1e-4 m/s^2``,
``eps_v = 1e-4 m/s``, 30 steps, ``U^c = 3.3e-3 m/s`` (1.3 % of ``v_max``) where the exact
per-step worst case at the first step is ``eps_v + w_max dt = 2e-4 m/s``. The pad costs offset
radius: with ``sigma`` the smallest singular value of ``G``, up to ``pi / sigma`` of ``R`` goes
to the chaser's own uncertainty, and less of it remains for the target's.

7. **Lost and late chaser measurements.** The loop keeps the last consistent chaser
   information, a measurement ``x_i`` made at ``t_i``, and at a cycle ``t`` uses the state
   predicted from it, ``xhat(t)``, rolled out exactly (zero-order hold of the continuous model)
   under the controls applied since ``t_i``. By step 1 the truth is ``xhat(t) + Phi(a) e +
   int_0^a Phi(a - s) E w(t_i + s) ds`` with ``e`` in ``X_0`` and ``a = t - t_i`` the age: the
   consistent set of the measurement propagated over the gap with the disturbance bound, as
   the target's set is propagated by its tube. So everything above holds with the time ``tau``
   counted from ``t_i``: the support of component ``c`` at ``tau`` after ``t`` is ``g_c(a +
   tau) + D_c(a + tau)`` (steps 2, 3), the reach at ``T_f`` moves by ``rho_0(a + h) + W(a +
   h)`` (step 6). The programs are built per *age bucket* ``j`` (the age lies in ``((j - 1)
   T_p, j T_p]`` for ``j >= 1``, ``T_p`` the period, and is 0 for ``j = 0``), so that a lost
   or late measurement builds no new program but the first of its bucket; a bound over the
   bucket's range ``[lo, hi]`` is a bound over every age in it: ``ghat`` over ``[lo, hi +
   h]`` (the tents of step 3 over the pieces that cover it), ``D`` at ``hi + h`` (it is
   non-decreasing), ``rho_0`` over ``[lo + h, hi + h]`` (Lipschitz on each piece with
   ``(eps_p + eps_v) |P A Phi(a)| e^{|A| q}``, the tents of step 3 again), ``W`` at ``hi + h``.
   The final plan (step 4) is tightened by ``U^f_c(n; j) = ghat_c[lo, hi + h] + D_c(hi + h)``;
   its miss bound is ``rho_0[lo + h, hi + h] + W(hi + h)`` (:meth:`ChaserBounds.tolerance`).
   The committing plan (step 5) must leave room for whatever the next cycle's information
   is, ``P`` steps on (``m = n - P``):

   a. *received*, of age ``a'`` in ``[0, a_n]`` (``a_n = T_p`` when late measurements are
      accepted, their bucket 1; 0 otherwise). The two estimates of the state at the next
      cycle differ by ``Phi(a + P dt) e + int_{t_i}^{t' - a'} Phi(t' - s) E w ds - Phi(a')
      e'``, so the tail moves at ``tau'`` after it by at most ``g_c(a + P dt + tau') +
      g_c(a' + tau') + D_c(a + P dt + tau') - D_c(a' + tau')``, and ``D_c(a' + tau') >=
      D_c(tau')``: within ``ghat_c[lo, hi + h] + ghat_c[0, a_n + m dt] + Delta_c(n; hi)``
      (``Delta`` of step 5 over windows ``hi + P dt`` long). The next final plan takes
      ``U^f_c(m; a_n) <= ghat_c[0, a_n + m dt] + D_c(a_n + m dt)``.
   b. *lost*: the next estimate is this one's prediction, the tail does not move, and the
      next final plan (bucket ``j + 1``, range ``[lo', hi + P dt]`` with ``lo' >= lo``) takes
      ``ghat_c[lo', hi + h] + D_c(hi + h)``, which is at most the sum below because
      ``Delta_c(n; hi) >= D_c(hi + h) - D_c(m dt)`` (its last window).

   So ``U^c_c(n; j) = ghat_c[lo, hi + h] + 2 ghat_c[0, a_n + m dt] + D_c(a_n + m dt) +
   Delta_c(n; hi)``, which is ``U^c`` of step 5 when ``j = 0`` and ``a_n = 0``; it bounds the
   plan's own needs too (``D_c(hi + h) <= Delta_c + D_c(m dt)``), so the plan in force keeps
   its limits when no re-plan follows. Its pad (step 6) is ``pi(n; j) = rho_0[lo + h, hi + h]
   + rho_0[m dt, m dt + a_n] + W(hi + h) - W(m dt)`` (case a in position at ``T_f``; case b
   moves nothing). A measurement older than the loop's accepted delay is not used: the
   information stays the older one (case b), whose bucket the plan made before covers.

8. **Obstacles.** A face ``p.x + h <= 0`` (unit ``p``, in position) is one more row in a
   fixed direction: by steps 2-3 the true position at every time is the planned set's plus a
   deviation whose component ``c`` is at most ``U_c`` in size, so its support in ``p`` is at
   most ``s(p) = sum_c |p_c| U_c`` (the box of the components' bounds, the position rows of
   ``U``), and the face is tightened to ``h + s(p)``. The planned set's own rows are the RTC
   ellipsoids of :mod:`rgocp.ocp.rows` (semi-major ``a = L dt / 2``, ``L = sqrt(d) v_max``
   of the program); a tightened ``v_max`` shrinks ``a``, and the next program's looser one
   would enlarge it, so the loop adds ``a(v_max) - a(v_max used)`` to the tightening: every
   program then carries the user's ``a`` (a larger semi-major only encloses more), and the
   recursive step of step 5 holds face by face (the tail's interval midpoints move by at most
   ``sum_c |p_c| shift_c``, which the weighted sum of ``U^c_c >= shift_c + U^f_c`` covers).
9. **Checking the chaser's measurements.** Two pieces of information, ``x_i`` made at
   ``t_i`` and a newer ``x_m`` made at ``t_m``, each predicted to the cycle's time ``t`` under
   the controls applied (``xhat_i``, ``xhat_m``), differ by step 1 by ``Phi(t - t_m) e_m -
   Phi(t - t_i) e_i - int_{t_i}^{t_m} Phi(t - s) E w(s) ds``, so in component ``c`` by at most
   ``g_c(t - t_m) + g_c(t - t_i) + w_max int_{t - t_m}^{t - t_i} f_c(r) dr``
   (:meth:`ChaserBounds.gap`: ``g`` bounded by the tents of step 3, the integral by the
   sub-grid pieces that cover it). A measurement beyond that is impossible under the model:
   the loop reports a model violation instead of using it.

Where it fails. If the disturbance or the measurement error leaves its bound, nothing above
holds. Step 9 sees a violation once two measurements disagree by more than the model allows
(not every violation does: a disturbance just beyond ``w_max`` can stay within the gap), and
the target's measurements are checked alike (:mod:`~rgocp.online.measurement`); the loop
reports what it used. A tightening that leaves no
room (``U`` beyond a limit, ``pi`` beyond ``delta_nom``) poses no program: the loop then keeps
the plan in force (mode ``kept_final``), whose own guarantee still holds. The buckets make the
bounds of an age the bounds of its whole bucket: a measurement late by 0.1 s is paid as one a
period old.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..checks import as_positive_float, as_positive_int
from ..errors import InvalidInputError

__all__ = ["SUBSTEPS", "ChaserBounds", "ChaserUncertainty", "StateMeasurement"]

#: Pieces per control interval of the sub-grid of step 3.
SUBSTEPS = 16


@dataclass(frozen=True)
class ChaserUncertainty:
    """The chaser's error bounds (module docstring).

    Parameters
    ----------
    w_max : float
        Bound of the 2-norm of the additive acceleration, m/s^2, >= 0.
    eps_position : float
        Bound of the 2-norm of the position measurement error, m, >= 0.
    eps_velocity : float
        Bound of the 2-norm of the velocity measurement error, m/s, >= 0.
    """

    w_max: float = 0.0
    eps_position: float = 0.0
    eps_velocity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("w_max", "eps_position", "eps_velocity"):
            value = as_positive_float(getattr(self, name), name, allow_zero=True)
            object.__setattr__(self, name, value)

    @property
    def exact(self) -> bool:
        """Whether every bound is zero (the undisturbed, perfectly known chaser)."""
        return self.w_max == 0 and self.eps_position == 0 and self.eps_velocity == 0


@dataclass(frozen=True)
class StateMeasurement:
    """A measurement of the chaser's state made at ``t`` (late if before the cycle's time).

    Parameters
    ----------
    t : float
        Time it was made, s.
    x : array_like, shape (n,)
        The measured state, within the bounds of :class:`ChaserUncertainty` of the true one.
    """

    t: float
    x: np.ndarray


class ChaserBounds:
    """The supports of step 2 on a sub-grid of the horizon, and the tightenings built on them.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Continuous-time state matrix.
    positions, velocities : array_like of int, shape (d,)
        Position and velocity components (the disturbance enters the velocities).
    dt : float
        Control interval, s.
    N : int
        Steps of the whole horizon.
    uncertainty : ChaserUncertainty
    substeps : int
        Pieces per interval of the sub-grid.

    Attributes
    ----------
    g : ndarray, shape (N Q + 1, n)
        ``g_c`` at the sub-grid points ``i dt / Q``.
    D : ndarray, shape (N Q + 1, n)
        Upper bounds of ``D_c`` there (cumulative, non-decreasing).
    W : ndarray, shape (N Q + 1,)
        Upper bounds of ``W`` there.
    rho0 : ndarray, shape (N + 1,)
        ``rho_0`` at the samples ``j dt``.
    """

    def __init__(
        self,
        A: np.ndarray,
        positions: object,
        velocities: object,
        dt: float,
        N: int,
        uncertainty: ChaserUncertainty,
        substeps: int = SUBSTEPS,
    ) -> None:
        A = np.asarray(A, dtype=float)
        n = A.shape[0]
        pos = np.asarray(positions, dtype=int)
        vel = np.asarray(velocities, dtype=int)
        if vel.size == 0 or pos.size == 0:
            raise InvalidInputError(
                "Expected the chaser to declare position and velocity components for its "
                "disturbance and measurement bounds."
            )
        self.uncertainty = uncertainty
        self.dt, self.N = float(dt), as_positive_int(N, "N")
        Q = self.Q = as_positive_int(substeps, "substeps")
        q = self.q = self.dt / Q
        steps = N * Q
        step = expm(A * q)
        flows = np.empty((steps + 1, n, n))
        flows[0] = np.eye(n)
        for i in range(steps):
            flows[i + 1] = flows[i] @ step
        eps_p, eps_v, w = uncertainty.eps_position, uncertainty.eps_velocity, uncertainty.w_max
        # Rows e_c^T Phi(tau): (T, n_c, n); their position and velocity blocks.
        self.g = eps_p * np.linalg.norm(flows[:, :, pos], axis=2) + eps_v * np.linalg.norm(
            flows[:, :, vel], axis=2
        )
        growth = float(np.exp(np.linalg.norm(A, 2) * q))
        # l_c(a) = |e_c^T A Phi(a)| e^{|A| q} on each piece [a, a + q] (step 3), (T - 1, n).
        rates = np.linalg.norm(np.einsum("cl,ilk->ick", A, flows[:-1]), axis=2) * growth
        self._g_lipschitz = (eps_p + eps_v) * rates
        f = np.linalg.norm(flows[:, :, vel], axis=2)  # f_c(r) = |E^T Phi(r)^T e_c|
        piece = q * 0.5 * (f[:-1] + f[1:]) + rates * q**2 / 4
        self.D = w * np.concatenate([np.zeros((1, n)), np.cumsum(piece, axis=0)])
        fW = np.linalg.norm(flows[:, pos][:, :, vel], ord=2, axis=(1, 2))
        lip_W = growth * np.linalg.norm(np.einsum("pl,ilk->ipk", A[pos], flows[:-1]), 2, (1, 2))
        piece_W = q * 0.5 * (fW[:-1] + fW[1:]) + lip_W * q**2 / 4
        self.W = w * np.concatenate([[0.0], np.cumsum(piece_W)])
        # rho_0 on the sub-grid and its Lipschitz constant on each piece (step 7).
        self._rho = eps_p * np.linalg.norm(flows[:, pos][:, :, pos], ord=2, axis=(1, 2)) + (
            eps_v * np.linalg.norm(flows[:, pos][:, :, vel], ord=2, axis=(1, 2))
        )
        self._rho_lipschitz = (eps_p + eps_v) * lip_W
        self.rho0 = self._rho[::Q]

    # -- step 7: the sub-grid pieces that cover a span ------------------------------------
    def _index(self, t: float, up: bool) -> int:
        """The sub-grid index at or below (``up=False``) or above ``t`` s, within the grid."""
        x = t / self.q
        i = int(np.ceil(x - 1e-9)) if up else int(np.floor(x + 1e-9))
        if not 0 <= i <= self.N * self.Q:
            raise InvalidInputError(
                f"Expected a time within the horizon [0, {self.N * self.dt:g}] s, got {t:g} s."
            )
        return i

    def _sup(self, values: np.ndarray, lipschitz: np.ndarray, lo: float, hi: float):
        """A bound of the sup over ``[lo, hi]`` s of a function known at the sub-grid points
        with the given Lipschitz constant on each piece (the tents of step 3)."""
        i, j = self._index(lo, up=False), self._index(hi, up=True)
        if i == j:
            return values[i].copy()
        tents = np.maximum(values[i:j], values[i + 1 : j + 1]) + lipschitz[i:j] * self.q / 2
        return tents.max(axis=0)

    # -- step 3 ------------------------------------------------------------------------------
    def ghat(self, n: int, age: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """A bound of ``sup g_c`` over ``[lo, hi + n dt]`` (``age = (lo, hi)`` s, step 7; the
        default ``[0, n dt]``), shape (n_state,)."""
        lo, hi = age
        return self._sup(self.g, self._g_lipschitz, lo, hi + max(n, 0) * self.dt)

    def window(self, n: int, P: int, hi: float = 0.0) -> np.ndarray:
        """``Delta_c(n; hi)``: a bound of ``D_c(tau + hi + P dt) - D_c(tau)`` for ``tau <= (n-P)
        dt`` (step 5; step 7 for ``hi > 0``)."""
        Q = self.Q
        top = self._index(hi, up=True) + n * Q
        starts = np.arange((n - P) * Q)  # pieces [i q, (i+1) q] covering tau
        if not starts.size:
            return self.D[top] - self.D[0]
        ends = np.minimum(starts + 1 + top - (n - P) * Q, top)
        return (self.D[ends] - self.D[starts]).max(axis=0)

    # -- steps 4, 5 and 7 --------------------------------------------------------------------
    def tightening(
        self, n: int, P: int, age: tuple[float, float] = (0.0, 0.0), next_age: float = 0.0
    ) -> np.ndarray:
        """What every limit gives up, per component (n_state,): ``U^f`` (``P = 0``) or ``U^c``.

        Parameters
        ----------
        n : int
            Remaining steps of the plan.
        P : int
            Steps to the next re-plan (0: a final plan).
        age : (float, float)
            The range ``[lo, hi]`` of the age of the chaser information the plan starts
            from, s (step 7; ``(0, 0)``: measured now).
        next_age : float
            ``a_n``: the largest age of the next cycle's information when it is received, s.
        """
        hi = age[1]
        top = self._index(hi, up=True) + n * self.Q
        if P == 0 or P >= n:
            return self.ghat(n, age) + self.D[top]
        m = n - P
        nearest = self.ghat(0, (0.0, next_age + m * self.dt))
        after = self.D[self._index(next_age, up=True) + m * self.Q]
        return self.ghat(n, age) + 2.0 * nearest + after + self.window(n, P, hi)

    # -- steps 6 and 7 -----------------------------------------------------------------------
    def _rho_sup(self, lo: float, hi: float) -> float:
        return float(self._sup(self._rho, self._rho_lipschitz, lo, hi))

    def pad(
        self, n: int, P: int, age: tuple[float, float] = (0.0, 0.0), next_age: float = 0.0
    ) -> float:
        """``pi(n; j)``, m: how far the reach of a committing plan moves by its next re-plan."""
        if P == 0 or P >= n:
            return 0.0
        lo, hi = age
        h, m = n * self.dt, (n - P) * self.dt
        moved = self.W[self._index(hi + h, up=True)] - self.W[self._index(m, up=False)]
        return self._rho_sup(lo + h, hi + h) + self._rho_sup(m, m + next_age) + float(moved)

    def gap(self, newer: float, older: float) -> np.ndarray:
        """The largest difference per component (n_state,) between two chaser measurements
        made ``newer`` and ``older`` s before now (``newer <= older``), both predicted to now
        under the controls applied, that the model allows (step 9)."""
        integral = self.D[self._index(older, up=True)] - self.D[self._index(newer, up=False)]
        return (
            self._sup(self.g, self._g_lipschitz, newer, newer)
            + self._sup(self.g, self._g_lipschitz, older, older)
            + integral
        )

    def tolerance(self, n: int, age: tuple[float, float] = (0.0, 0.0)) -> float:
        """``rho_0 + W`` at ``T_f``, m: the chaser's part of the final miss of a final plan
        made ``n`` steps before ``T_f`` from information of an age in ``age`` (s)."""
        lo, hi = age
        h = n * self.dt
        return self._rho_sup(lo + h, hi + h) + float(self.W[self._index(hi + h, up=True)])
