r"""Reach adversaries of the harness: disturbances and measurement errors aimed at the guarantee.

The loop's promises are linear in what the adversary controls. For a linear chaser ``x' = A x
+ B u + E w`` the state at ``t*`` is ``Phi(t* - t) x(t) + int_t^t* Phi(t* - s) (B u + E w) ds``
(``Phi(tau) = e^{A tau}``), so every functional ``c^T x(t*)`` is affine in ``w`` and in the
state errors. The adversary of this module picks, every control interval, one functional the
guarantee bounds and maximises it exactly over the admissible disturbances of the harness
(:func:`worst_disturbance`), and puts the measurement errors at the corner of their bounds
that moves the same functional.

Two aims (:class:`ReachAdversary`, ``aim``):

- ``miss``: the final reach. While a committing plan is in force, the next measurement checks
  its promise: its tail, rolled out from the chaser's next measured state, reaches the truth
  ``y`` (a least-norm witness ``s = M (y - z)``, ``M = G^+ / R``, of norm at most 1,
  :func:`~rgocp.online.simulate.check_step`). The adversary predicts that witness from the
  true state (the plan's own controls to the next measurement), takes the shift ``d`` of the
  endpoint ``z`` of norm ``pi`` (the plan's pad, what the plan allows for) that makes it
  largest (:func:`largest_witness`: exactly, a quadratic's maximum on a sphere) and pushes
  ``z`` along ``-d``: ``c = P^T unit(-d)`` at ``T_f``. Once the plan is final (the loop
  applies its offset, read from the loop when it is chosen) it pushes the endpoint away from
  ``y``: ``c = P^T unit(z - y)``, ``z`` the true endpoint predicted under the applied controls.
- ``limits``: the tightest limit. From the true state it predicts, under the plan in force's
  controls (with the final offset once chosen), the trajectory at every piece's end and every
  dense time of the harness (``speed_points`` inside each piece), and for each limit row ``c^T
  x <= b`` (``v_max`` on each velocity component, both signs; the state box; the obstacles'
  faces ``n.p + h <= 0``) the worst it can be made by a disturbance from now on, ``c^T x(t*) +
  V_c(t* - t)`` (:func:`worst_disturbance`'s value, which depends on the lag alone); it aims
  at the row and time with the least slack. ``u_max`` cannot be aimed at directly (the loop's
  controls are certified for every offset of the unit ball): it is reached through the
  re-plan's response, the corrections the miss aim forces.

Measurement errors, for the same functional ``c`` at ``t*``: the chaser's error ``e = x -
x_m`` moves ``c^T x(t*)`` by ``c^T Phi(t* - t) e``, largest at ``e_p = eps_p unit(P Phi^T
c)``, ``e_v = eps_v unit(V Phi^T c)`` (Cauchy-Schwarz on each block, as uncertainty step 2).
Under the miss aim the sign alternates between measurements: a promise checked at ``k + 1``
moves by ``Phi e_k - Phi e_{k+1}`` (the plan is made from ``x_m(k)`` and re-checked from
``x_m(k+1)``), so ``+`` at even and ``-`` at odd measurements makes every second promise meet
both errors at their worst, with the disturbance. Under the limits aim it is ``+`` (the truth
beyond the measurement, towards the limit). The target's errors move the estimate of the grasp
point along the position part of ``c`` (:meth:`ReachAdversary.target_direction`;
:class:`~rgocp.online.simulate.AimedSensor`).

Lost and late chaser measurements keep the harness's rates, but under the miss aim they fall
only where the next measured error has the sign opposite to the last one
(:meth:`ReachAdversary.loss_weight`); the target's keep the harness's random draws.

What is exact and what is not: each interval's disturbance is the exact maximiser of its
functional over the harness's piecewise-constant disturbances (module
:func:`worst_disturbance`, checked against a brute-force search in the tests); the choice of
functional is greedy (one period ahead for the promise, the current prediction for the limits),
so the adversary is a strong search, not a proof that no worse disturbance exists.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any

import numpy as np
from scipy.linalg import expm

from ..errors import InvalidInputError

__all__ = ["AIMS", "ReachAdversary", "largest_witness", "observing", "worst_disturbance"]

#: What :class:`ReachAdversary` aims at (module docstring).
AIMS = ("miss", "limits")


class _Flow:
    """``Phi(tau) = e^{A tau}`` and ``Gamma(tau) = int_0^tau Phi(r) E dr``, cached by ``tau``
    (one ``expm`` of ``[[A, E], [0, 0]] tau`` each)."""

    def __init__(self, A: np.ndarray, E: np.ndarray) -> None:
        n, d = E.shape
        self.n = n
        self.block = np.zeros((n + d, n + d))
        self.block[:n, :n], self.block[:n, n:] = A, E
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(float(tau), 12)
        if key not in self._cache:
            F = expm(self.block * key)
            self._cache[key] = (F[: self.n, : self.n], F[: self.n, self.n :])
        return self._cache[key]


def worst_disturbance(
    A: np.ndarray,
    E: np.ndarray,
    c: np.ndarray,
    t_star: float,
    starts: np.ndarray,
    h: float,
    w_max: float,
    flow: Any = None,
) -> tuple[np.ndarray, float]:
    r"""The admissible disturbance, constant on each piece ``[a, a + h]``, that makes ``c^T
    x(t*)`` largest, and how much it adds.

    1. **Linearity.** By variation of constants ``x(t*) = Phi(t* - t0) x(t0) + int_t0^t*
       Phi(t* - s) (B u(s) + E w(s)) ds``: ``c^T x(t*)`` is the value without disturbance plus
       ``sum_i g_i^T w_i``, one term per piece with ``w = w_i`` on it.
    2. **One piece.** For a piece ``[a, a + h]`` with ``a < t*``, let ``b = min(a + h, t*)``.
       Then ``int_a^b Phi(t* - s) E ds = Phi(t* - b) Gamma(b - a)``, ``Gamma(q) = int_0^q
       Phi(r) E dr`` (substitute ``r = b - s``), so ``g_i = Gamma(b - a)^T Phi(t* - b)^T c``:
       the integral over the piece of ``E^T Phi(t* - s)^T c``. A piece that starts at or
       after ``t*`` does not move ``x(t*)``: ``g_i = 0``.
    3. **The maximiser.** The pieces' ``w_i`` are independent, each with ``|w_i| <= w_max``,
       so the maximum of the sum is the sum of the maxima, ``w_max |g_i|``, attained at ``w_i
       = w_max unit(g_i)`` (Cauchy-Schwarz; any admissible ``w_i`` where ``g_i = 0``, 0 here).
    4. **Against the model's worst case.** The model allows any measurable ``w``; its worst
       case is ``w_max int |E^T Phi(t* - s)^T c| ds`` (uncertainty step 2), which is at least
       ``sum_i w_max |g_i|`` (the triangle inequality under each piece's integral), with
       equality where ``E^T Phi(t* - s)^T c`` keeps its direction over each piece: for the
       double integrator always (``E^T Phi(r)^T c = c_v + r c_p``, ``c_p`` and ``c_v`` the
       position and velocity parts, turns only where ``c_p`` and ``c_v`` are not parallel,
       within a piece by an angle of order ``h / (t* - s)``). The harness's disturbances are
       piecewise constant, so this is the worst among those it can apply.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    E : ndarray, shape (n, d)
    c : ndarray, shape (n,)
    t_star : float
        Time of the functional, s.
    starts : ndarray, shape (K,)
        Start times of the pieces, s.
    h : float
        Length of each piece, s.
    w_max : float
        Bound of ``|w|``, m/s^2.
    flow : callable, optional
        ``tau -> (Phi(tau), Gamma(tau))``; built from ``A`` and ``E`` when omitted.

    Returns
    -------
    w : ndarray, shape (K, d)
    value : float
        ``sum_i g_i^T w_i``, the largest increase of ``c^T x(t*)``.
    """
    c = np.asarray(c, dtype=float)
    if c.shape != (A.shape[0],):
        raise InvalidInputError(f"Expected `c` of shape ({A.shape[0]},), got {c.shape}.")
    flow = _Flow(A, E) if flow is None else flow
    starts = np.atleast_1d(np.asarray(starts, dtype=float))
    w = np.zeros((starts.size, E.shape[1]))
    value = 0.0
    for i, a in enumerate(starts):
        if a >= t_star - 1e-12:
            continue
        b = min(a + h, t_star)
        phi, _ = flow(t_star - b)
        _, gamma = flow(b - a)
        g = gamma.T @ (phi.T @ c)
        size = float(np.linalg.norm(g))
        if size > 0:
            w[i] = w_max * g / size
            value += w_max * size
    return w, value


def largest_witness(a: np.ndarray, M: np.ndarray, rho: float) -> tuple[float, np.ndarray]:
    """``max |a + M d|`` over ``|d| <= rho`` and a maximiser ``d``: the largest least-norm
    witness of the truth moved by up to ``rho``.

    The maximum of a convex function lies on the sphere ``|d| = rho``; there ``(mu I - M^T M)
    d = M^T a`` with ``mu >= lambda_max`` (the condition of a global maximum of a quadratic on
    a sphere), so in the eigenbasis ``d_i = b_i / (mu - lambda_i)``, ``b = M^T a``, and
    ``sum_i d_i^2`` falls from infinity to 0 on ``(lambda_max, inf)``: one root, by
    bisection (``mu <= lambda_max + |b| / rho`` makes every term at most ``b_i^2 rho^2 /
    |b|^2``). If ``b`` has no part along the top eigenvector and the rest stays inside the
    sphere (the hard case), ``mu = lambda_max`` and the top eigenvector fills ``d`` up. The
    candidates are compared by value, the top eigenvector among them.
    """
    if rho <= 0:
        return float(np.linalg.norm(a)), np.zeros(M.shape[1])
    lam, V = np.linalg.eigh(M.T @ M)
    b = V.T @ (M.T @ a)
    top = lam[-1]
    rest = lam < top * (1 - 1e-12)

    def length(mu: float) -> float:
        return float(np.linalg.norm(b / (mu - lam)))

    candidates = []
    if np.all(np.abs(b[~rest]) <= 1e-14 * max(1.0, np.linalg.norm(b))):  # the hard case
        d = np.zeros_like(b)
        d[rest] = b[rest] / (top - lam[rest])
        fill = rho**2 - float(d @ d)
        if fill >= 0:
            d[np.flatnonzero(~rest)[0]] = np.sqrt(fill)
            candidates.append(d)
    low, high = top, top + float(np.linalg.norm(b)) / rho + 1e-300
    if np.linalg.norm(b) > 0:
        for _ in range(200):
            mid = 0.5 * (low + high)
            if mid in (low, high):
                break
            low, high = (mid, high) if length(mid) > rho else (low, mid)
        d = b / (high - lam)
        candidates.append(d * rho / max(float(np.linalg.norm(d)), 1e-300))
    along = np.zeros_like(b)
    along[-1] = rho
    candidates.append(along)
    values = [float(np.linalg.norm(a + M @ (V @ d))) for d in candidates]
    best = int(np.argmax(values))
    return values[best], V @ candidates[best]


class ReachAdversary:
    """Disturbances and measurement errors aimed at the guarantee (module docstring).

    Parameters
    ----------
    online : OnlineInterception
        The loop (its problem, measurement steps, initial plan and endpoint maps are read).
    plant : DisturbedPlant
        The harness's chaser: its continuous model, pieces and dense times, and its
        uncertainty (the truth's bounds, which a weakened loop may understate).
    y : ndarray, shape (3,)
        The true grasp point at ``T_f``, m.
    aim : {"miss", "limits"}
    speed_points : int
        Times inside each piece at which the harness checks the limits.

    Attributes
    ----------
    plan : Plan
        The plan in force (:func:`observing` keeps it current).
    final : bool
        Whether the loop has made its plan final (no re-plan follows).
    offset : ndarray or None
        The final plan's unit offset, once the loop has chosen it.
    aims : list of tuple
        Per control interval: the global step, the aim's name (``promise``, ``miss`` or a
        limit's) and ``t*``.
    """

    def __init__(self, online, plant, y, aim: str, speed_points: int) -> None:
        if aim not in AIMS:
            raise InvalidInputError(f"Expected `aim` in {AIMS}, got {aim!r}.")
        p = online.problem
        self.online, self.plant, self.aim = online, plant, aim
        self.y = np.asarray(y, dtype=float)
        self.pos, self.vel = plant.pos, plant.vel
        self.A, self.E, self.dt, self.N = plant.A, plant.E, p.dt, p.N
        self.T = p.N * p.dt
        self.h = plant.h
        self.pieces = round(p.dt / plant.h)
        self.w_max = plant.uncertainty.w_max
        self.eps_p = plant.uncertainty.eps_position
        self.eps_v = plant.uncertainty.eps_velocity
        self.flow = _Flow(self.A, self.E)
        self.sub = speed_points + 1  # dense times per piece, its end included
        self.plan = online.initial_plan
        self.final = not online.measurement_steps
        self.offset: np.ndarray | None = None
        self.measurements = 0
        self.aims: list[tuple[int, str, float]] = []
        n = self.A.shape[0]
        self._aim = (np.zeros(n), self.T)  # the functional and its time
        self._rows = self._limit_rows(p)
        self._gains = self._lag_gains() if self._rows[0].size else None

    # -- what the loop does next -------------------------------------------------------
    def _controls(self, k: int, u: np.ndarray) -> np.ndarray:
        """The controls from step ``k`` to ``T_f``: ``u`` now, then the plan in force's (with
        its final offset once chosen), shape (N - k, m)."""
        plan = self.plan
        j = k - plan.start
        controls = np.array(plan.u[j:], dtype=float)
        if self.offset is not None:
            controls[max(plan.offset_start - j, 0) :] += plan.R * self.offset
        controls[0] = u
        return controls

    def _roll(self, x: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The undisturbed states at the sample times after ``x``, shape (len, n)."""
        Ad, Bd = self.plant.Ad, self.plant.Bd
        out = []
        for u in controls:
            x = Ad @ x + Bd @ u
            out.append(x)
        return np.array(out)

    def _next_measurement(self, k: int) -> int | None:
        later = [s for s in self.online.measurement_steps if s > k]
        return later[0] if later and not self.final else None

    # -- the two aims ------------------------------------------------------------------
    def _aim_miss(self, k: int, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, str]:
        """``c`` at ``T_f`` (module docstring, ``miss``) and its name."""
        n = self.A.shape[0]
        controls = self._controls(k, u)
        states = self._roll(x, controls)
        k_next = self._next_measurement(k)
        c = np.zeros(n)
        if k_next is None:  # final: away from the truth
            c[self.pos] = _unit_or(states[-1][self.pos] - self.y, self.pos.size)
            return c, "miss"
        plan = self.plan
        x_next = states[k_next - k - 1]
        final, G, _ = self.online.endpoint_map(plan, k_next, x_next)
        if plan.R <= 0:
            c[self.pos] = _unit_or(final - self.y, self.pos.size)
            return c, "promise"
        M = np.linalg.pinv(G) / plan.R
        a = M @ (self.y - final)
        rho = plan.pad if plan.pad > 0 else 1e-3
        _, d = largest_witness(a, M, rho)
        c[self.pos] = _unit_or(-d, self.pos.size)
        return c, "promise"

    def _limit_rows(self, problem) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """The problem's limit rows ``C x <= b`` with their names."""
        n = self.A.shape[0]
        rows, bounds, names = [], [], []
        if problem.v_max is not None:
            for i in self.vel:
                for sign in (1.0, -1.0):
                    c = np.zeros(n)
                    c[i] = sign
                    rows.append(c), bounds.append(problem.v_max), names.append("v_max")
        for side, limits in ((1.0, problem.state_upper), (-1.0, problem.state_lower)):
            if limits is None:
                continue
            for i, b in enumerate(np.asarray(limits, dtype=float)):
                if np.isfinite(b):
                    c = np.zeros(n)
                    c[i] = side
                    rows.append(c), bounds.append(side * b)
                    names.append("state_upper" if side > 0 else "state_lower")
        for face in problem.obstacles or ():
            c = np.zeros(n)
            c[self.pos] = face.normal
            rows.append(c), bounds.append(-face.offset), names.append("obstacles")
        return np.array(rows).reshape(-1, n), np.array(bounds), names

    def _lag_gains(self) -> np.ndarray:
        """``V[r, m]``: the most a disturbance from a piece boundary can add to row ``r`` at
        the lag ``m h / sub`` after it (:func:`worst_disturbance`'s value; time-invariant, so
        one table), shape (rows, sub * pieces * N + 1)."""
        C = self._rows[0]
        q = self.sub
        total = q * self.pieces * self.N
        # f_full[m]: a whole piece ending m h / q before t*; f_part[b]: the piece holding t*,
        # b h / q of it before t*.
        f_full = np.empty((len(C), total + 1))
        _, gamma_h = self.flow(self.h)
        for m in range(total + 1):
            phi, _ = self.flow(m * self.h / q)
            f_full[:, m] = np.linalg.norm(C @ phi @ gamma_h, axis=1)
        f_part = np.zeros((len(C), q + 1))
        for b in range(1, q + 1):
            _, gamma = self.flow(b * self.h / q)
            f_part[:, b] = np.linalg.norm(C @ gamma, axis=1)
        V = np.zeros((len(C), total + 1))
        for b in range(1, q + 1):
            lags = np.arange(b, total + 1, q)  # t* b h / q past a piece boundary
            before = np.concatenate(
                [np.zeros((len(C), 1)), np.cumsum(f_full[:, lags[:-1]], axis=1)], axis=1
            )
            V[:, lags] = self.w_max * (f_part[:, [b]] + before)
        return V

    def _dense(self, x: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The undisturbed states at the lags ``m h / sub``, ``m = 1, 2, ...``, to ``T_f``."""
        out = []
        q = self.sub
        for u in controls:
            for _ in range(self.pieces):
                start = x
                for b in range(1, q + 1):
                    phi, _ = self.flow(b * self.h / q)
                    out.append(phi @ start + self._input(b * self.h / q) @ u)
                x = out[-1]
        return np.array(out)

    def _input(self, tau: float) -> np.ndarray:
        """``int_0^tau Phi(r) B dr`` (cached)."""
        cache = self.__dict__.setdefault("_inputs", {})
        key = round(float(tau), 12)
        if key not in cache:
            n, m = self.plant.B.shape
            block = np.zeros((n + m, n + m))
            block[:n, :n], block[:n, n:] = self.A, self.plant.B
            cache[key] = expm(block * key)[:n, n:]
        return cache[key]

    def _aim_limits(self, k: int, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float, str]:
        """The row and time of the least slack after the worst disturbance from now."""
        C, b, names = self._rows
        if not len(C):
            c, name = self._aim_miss(k, x, u)
            return c, self.T, name
        states = self._dense(x, self._controls(k, u))
        lags = np.arange(1, len(states) + 1)
        slack = states @ C.T - b + self._gains[:, lags].T  # (times, rows)
        time, row = np.unravel_index(int(np.argmax(slack)), slack.shape)
        t_star = k * self.dt + (time + 1) * self.h / self.sub
        return C[row], t_star, names[row]

    # -- what the plant asks -----------------------------------------------------------
    def _choose(self, k: int, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float, str]:
        if self.aim == "miss":
            c, name = self._aim_miss(k, x, u)
            return c, self.T, name
        return self._aim_limits(k, x, u)

    def prime(self, x: np.ndarray) -> None:
        """Aim before the first interval (for the initial state's error), from ``x`` under
        the initial plan's first control."""
        plan = self.plan
        c, t_star, _ = self._choose(plan.start, np.asarray(x, dtype=float), plan.u[0])
        self._aim = (c, t_star)

    def disturbances(self, k: int, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The disturbance on each piece of interval ``k`` from the true state ``x`` under
        ``u``, shape (pieces, d)."""
        c, t_star, name = self._choose(k, x, u)
        self._aim = (c, t_star)
        self.aims.append((k, name, t_star))
        starts = k * self.dt + self.h * np.arange(self.pieces)
        w, _ = worst_disturbance(self.A, self.E, c, t_star, starts, self.h, self.w_max, self.flow)
        # Pieces after t* move nothing of the aim: the last aimed piece's disturbance there.
        aimed = np.flatnonzero(np.linalg.norm(w, axis=1) > 0)
        if aimed.size:
            w[aimed[-1] + 1 :] = w[aimed[-1]]
        return w

    def chaser_error(self, t: float) -> np.ndarray:
        """``e = x - x_m`` at time ``t`` at the corner of its bounds along the aim (module
        docstring), slightly inside the bounds (they are closed, the rounding is not)."""
        c, t_star = self._aim
        if self.aim == "miss" and self.measurements % 2:
            c = -c
        self.measurements += 1
        q = self.flow(max(t_star - t, 0.0))[0].T @ c
        e = np.zeros_like(q)
        for index, eps in ((self.pos, self.eps_p), (self.vel, self.eps_v)):
            e[index] = eps * (1 - 1e-9) * _unit_or(q[index], index.size)
        return e

    def loss_weight(self) -> float:
        """How much likelier than the harness's rates a chaser measurement is lost or late
        now: under the miss aim twice after a ``+`` error and never after a ``-`` one (the
        same share on average), so that a lost or late measurement falls between two errors
        of opposite signs, where the plan predicted over the gap (its pad for an older
        information, uncertainty step 7) meets both at their worst with the disturbance of
        the longer gap; 1 under the limits aim."""
        if self.aim != "miss":
            return 1.0
        return 2.0 if self.measurements % 2 else 1e-300

    def target_direction(self) -> np.ndarray:
        """The world direction, shape (3,), along which the target's errors move the grasp
        point's estimate: the position part of the aim (the velocity part along the same
        axes where the aim has no position part: faster there)."""
        c, _ = self._aim
        part = c[self.pos] if np.any(c[self.pos]) else c[self.vel]
        return _unit_or(part, self.pos.size)


def _unit_or(v: np.ndarray, size: int) -> np.ndarray:
    """``v / |v|``, or the first axis when ``v`` is (numerically) zero."""
    v = np.asarray(v, dtype=float)
    norm = float(np.linalg.norm(v))
    if norm > 1e-300:
        return v / norm
    out = np.zeros(size)
    out[0] = 1.0
    return out


@contextmanager
def observing(online, adversary: ReachAdversary):
    """While open, every cycle of ``online`` tells ``adversary`` the plan in force and
    whether it is final, and the loop's final offset when it is chosen (the harness knows
    the plan; the loop is not changed: two of its methods are wrapped on this instance)."""
    cycle, final_offset = online._cycle, online._final_offset

    def watched_cycle(*args, **kwargs):
        out = cycle(*args, **kwargs)
        step = out[0]
        adversary.plan = step.plan
        adversary.final = step.mode != "replan"
        adversary.offset = None  # a stop rule's trial offset is not the applied one
        return out

    def watched_offset(*args, **kwargs):
        out = final_offset(*args, **kwargs)
        if adversary.final:
            adversary.offset = np.asarray(out[0] if isinstance(out, tuple) else out)
        return out

    online._cycle, online._final_offset = watched_cycle, watched_offset
    try:
        yield adversary
    finally:
        del online._cycle, online._final_offset
