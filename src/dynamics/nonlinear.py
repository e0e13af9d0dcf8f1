"""Controlled systems ``x' = f(x, u)`` from a user callable, discretised by RK4 under ZOH controls.

The control is held constant over each interval of length ``dt`` (zero-order hold) and each
interval is integrated by ``substeps`` classical Runge-Kutta steps. :meth:`Dynamics.rollout`
returns the states at the interval ends; :meth:`Dynamics.linearize_rollout` also returns the
derivative of every state with respect to every control, obtained by differentiating the RK4
recursion itself (the variational equations of the discrete map), so it is the exact Jacobian of
what :meth:`Dynamics.rollout` computes whenever the Jacobian of ``f`` is exact.

:class:`rgocp.dynamics.LinearDynamics` derives from :class:`Dynamics` and overrides both methods
with exact zero-order-hold formulas, so the layers above treat every model alike and branch on
:attr:`Dynamics.is_linear` only to use the linear structure.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

import numpy as np

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..errors import InvalidInputError
from .derivative_bounds import DerivativeBounds

__all__ = ["FD_STEP", "Dynamics"]

#: Relative step of the central finite differences, ``h_i = FD_STEP * max(1, |z_i|)``: the cube
#: root of the machine epsilon balances the O(h^2) truncation error against the O(eps / h)
#: rounding error of a central difference.
FD_STEP = float(np.finfo(float).eps ** (1.0 / 3.0))


def _check_indices(indices: object, name: str, n_state: int) -> np.ndarray | None:
    if indices is None:
        return None
    array = np.asarray(indices)
    if array.ndim != 1 or not np.issubdtype(array.dtype, np.integer):
        raise InvalidInputError(
            f"Expected `{name}` to be a 1-D sequence of integers, got {indices!r}."
        )
    if np.any(array < 0) or np.any(array >= n_state) or np.unique(array).size != array.size:
        raise InvalidInputError(
            f"Expected `{name}` to hold distinct state indices in [0, {n_state}), got {indices!r}."
        )
    return array.astype(int)


def _check_derivative_bounds(bounds: object, n_state: int) -> object:
    """``bounds`` if it is a DerivativeBounds on an ``n_state`` box (or None)."""
    if bounds is None:
        return None
    if not isinstance(bounds, DerivativeBounds):
        raise InvalidInputError(
            f"Expected `derivative_bounds` to be a DerivativeBounds or None, got "
            f"{type(bounds).__name__}."
        )
    if bounds.n_state != n_state:
        raise InvalidInputError(
            f"Expected `derivative_bounds` on a box of n_state = {n_state} states, got a box of "
            f"{bounds.n_state}."
        )
    return bounds


def _time_first(f: Callable[..., object], name: str) -> bool:
    """Whether ``f`` is written ``f(t, x, u)`` (scipy's order) rather than ``f(x, u)``.

    Told from its signature: three required positional parameters mean ``(t, x, u)``, two mean
    ``(x, u)``. A callable without an inspectable signature (a builtin, some C extensions) is
    taken as ``(x, u)``.
    """
    try:
        parameters = inspect.signature(f).parameters.values()
    except (TypeError, ValueError):
        return False
    positional = [
        p
        for p in parameters
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty
    ]
    if len(positional) == 3:
        return True
    if len(positional) == 2 or any(p.kind is p.VAR_POSITIONAL for p in parameters):
        return False
    names = ", ".join(p.name for p in positional)
    raise InvalidInputError(
        f"Expected `{name}` to take (x, u), or (t, x, u) as scipy's solve_ivp does, got a "
        f"callable of ({names})."
    )


def _autonomous(f: Callable[..., object]) -> Callable[[np.ndarray, np.ndarray], object]:
    """``f(t, x, u)`` as ``(x, u) -> f(0, x, u)``: rgocp's models do not depend on time."""

    def at_zero(x: np.ndarray, u: np.ndarray) -> object:
        return f(0.0, x, u)

    return at_zero


def _infer_n_state(n_state: object, positions: object, velocities: object) -> object:
    """``n_state``, or the size of a state made of the declared positions and velocities."""
    if n_state is not None:
        return n_state
    if positions is not None and velocities is not None:
        indices = np.concatenate([np.ravel(positions), np.ravel(velocities)])
        if np.array_equal(np.sort(indices), np.arange(indices.size)):
            return int(indices.size)
    raise InvalidInputError(
        "Expected `n_state`, or `position_indices` and `velocity_indices` that together "
        "number the whole state (0 .. n-1) so that n_state can be inferred; got neither."
    )


class Dynamics:
    """A controlled system ``x' = f(x, u)``, discretised by RK4 under zero-order-hold controls.

    Parameters
    ----------
    f : callable
        ``f(x, u) -> x'``, or ``f(t, x, u) -> x'`` written in scipy's order (told from its
        signature: three required positional parameters; ``t`` is passed as 0, the models here
        are autonomous, and a probe that finds ``f`` changing with ``t`` raises). With
        ``vectorized=True`` it takes ``x`` of shape (B, n) and ``u`` of shape (B, m) and returns
        (B, n); otherwise it takes (n,) and (m,) and returns (n,).
    n_state : int, optional
        Dimension ``n``. Inferred when ``position_indices`` and ``velocity_indices`` together
        number the whole state (positions and velocities only, the usual mechanical model).
    n_control : int
        Dimension ``m``.
    jacobian : callable, optional
        ``jacobian(x, u) -> (df/dx, df/du)`` (or ``jacobian(t, x, u)``) of shapes (n, n) and
        (n, m), or (B, n, n) and (B, n, m) when vectorised. When omitted, central finite
        differences with relative step :data:`FD_STEP` are used.
    substeps : int, optional
        RK4 steps per control interval.
    vectorized : bool, optional
        Whether ``f`` and ``jacobian`` accept a leading batch axis.
    position_indices, velocity_indices : sequence of int, optional
        Which states are positions and which are velocities, for the layers that impose limits
        on them.
    derivative_bounds : DerivativeBounds, optional
        Bounds of ``f`` and its first and second derivatives on a state box
        (:class:`~rgocp.dynamics.DerivativeBounds`, valid over the problem's
        admissible controls): with them the SCP certifies its answers
        (:func:`~rgocp.reach.nonlinear_bounds.general_bound`). They are the user's claim; the
        certificate is only as good as they are.

    Raises
    ------
    InvalidInputError
        At construction, from one probe call of ``f`` at a fixed state and control: when ``f``
        raises there (the message shows the shapes it was given), returns another shape than
        ``(n,)`` (or ``(B, n)``), or depends on ``t``.
    """

    is_linear = False

    def __init__(
        self,
        f: Callable[..., np.ndarray],
        n_state: int | None = None,
        n_control: int | None = None,
        jacobian: Callable[..., tuple[np.ndarray, np.ndarray]] | None = None,
        *,
        substeps: int = 4,
        vectorized: bool = False,
        position_indices: object = None,
        velocity_indices: object = None,
        derivative_bounds: object = None,
    ) -> None:
        if not callable(f):
            raise InvalidInputError(f"Expected `f` to be callable, got {type(f).__name__}.")
        if jacobian is not None and not callable(jacobian):
            raise InvalidInputError(
                f"Expected `jacobian` to be callable or None, got {type(jacobian).__name__}."
            )
        if n_control is None:
            raise InvalidInputError(
                "Expected `n_control`, the number of controls m (u has shape (m,)), got None."
            )
        timed = _time_first(f, "f")
        self._f = _autonomous(f) if timed else f
        if jacobian is not None and _time_first(jacobian, "jacobian"):
            jacobian = _autonomous(jacobian)
        self._jacobian = jacobian
        n_state = _infer_n_state(n_state, position_indices, velocity_indices)
        self._n = as_positive_int(n_state, "n_state")
        self._m = as_positive_int(n_control, "n_control")
        self._substeps = as_positive_int(substeps, "substeps")
        self._vectorized = bool(vectorized)
        self._positions = _check_indices(position_indices, "position_indices", self._n)
        self._velocities = _check_indices(velocity_indices, "velocity_indices", self._n)
        self._derivative_bounds = _check_derivative_bounds(derivative_bounds, self._n)
        self._probe(f if timed else None)

    def _probe(self, timed: Callable[..., object] | None) -> None:
        """Call ``f`` once where the user can read the error, not deep inside a solve."""
        rng = np.random.default_rng(0)
        x, u = rng.uniform(0.1, 1.0, (1, self._n)), rng.uniform(0.1, 1.0, (1, self._m))
        try:
            value = self._eval(x, u, finite=False)
        except InvalidInputError:
            raise
        except Exception as exc:
            shapes = (
                f"x of shape {x.shape}, u of shape {u.shape}"
                if self._vectorized
                else (f"x of shape ({self._n},), u of shape ({self._m},)")
            )
            raise InvalidInputError(
                f"Calling `f` with {shapes} (n_state={self._n}, n_control={self._m}) raised "
                f"{type(exc).__name__}: {exc}. Expected f(x, u) -> dx/dt of shape "
                f"({self._n},), or f(t, x, u) in scipy's order."
            ) from exc
        if timed is not None:
            later = timed(1.0, x if self._vectorized else x[0], u if self._vectorized else u[0])
            if not np.allclose(np.asarray(later, dtype=float).reshape(value.shape), value):
                raise InvalidInputError(
                    "Expected `f(t, x, u)` not to depend on t (rgocp's models are autonomous: "
                    "x' = f(x, u)), got different values at t = 0 and t = 1."
                )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_state={self.n_state}, n_control={self.n_control})"

    @property
    def n_state(self) -> int:
        """Number of states ``n``."""
        return self._n

    @property
    def n_control(self) -> int:
        """Number of controls ``m``."""
        return self._m

    @property
    def substeps(self) -> int:
        """RK4 steps per control interval."""
        return self._substeps

    @property
    def derivative_bounds(self) -> object:
        """The user's :class:`~rgocp.dynamics.DerivativeBounds`, or None."""
        return self._derivative_bounds

    @property
    def position_indices(self) -> np.ndarray | None:
        """Indices of the position states, or None if not declared."""
        return None if self._positions is None else self._positions.copy()

    @property
    def velocity_indices(self) -> np.ndarray | None:
        """Indices of the velocity states, or None if not declared."""
        return None if self._velocities is None else self._velocities.copy()

    def rollout(self, x0: object, u: object, dt: float) -> np.ndarray:
        """States under piecewise-constant controls.

        Parameters
        ----------
        x0 : array_like, shape (n,) or (M, n)
            Initial state(s).
        u : array_like, shape (N, m) or (M, N, m)
            Controls, ``u[i]`` held over ``[i dt, (i + 1) dt)``.
        dt : float
            Control interval, seconds, > 0.

        Returns
        -------
        numpy.ndarray, shape (N+1, n), or (M, N+1, n) when ``x0`` or ``u`` is batched
            ``x[k]`` is the state at time ``k dt``.
        """
        x0, u, dt, batched = self._check_rollout(x0, u, dt)
        X = self._rollout(x0, u, dt)
        return X if batched else X[0]

    def linearize_rollout(self, x0: object, u: object, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """States and their derivatives with respect to the controls.

        Parameters are those of :meth:`rollout`.

        Returns
        -------
        states : numpy.ndarray, shape (N+1, n) or (M, N+1, n)
            As :meth:`rollout`.
        jacobian : numpy.ndarray, shape (N+1, n, N, m) or (M, N+1, n, N, m)
            ``jacobian[k, :, j, :] = d x_k / d u_j``, zero for ``j >= k``.
        """
        x0, u, dt, batched = self._check_rollout(x0, u, dt)
        X, D = self._linearize(x0, u, dt)
        return (X, D) if batched else (X[0], D[0])

    def field(self, x: object, u: object) -> np.ndarray:
        """The vector field ``f(x, u)`` on a batch: x (B, n), u (B, m) -> (B, n)."""
        x = as_finite_array(x, "x", (None, self._n))
        u = as_finite_array(u, "u", (x.shape[0], self._m))
        return self._eval(x, u)

    def held_field(self, u: object) -> Callable[[float, np.ndarray], np.ndarray]:
        """The vector field under held controls, as the ``fun(t, y)`` of ``solve_ivp``.

        Parameters
        ----------
        u : array_like, shape (B, m)
            One control per stacked state, held while the function is used.

        Returns
        -------
        callable
            ``fun(t, y)``: the B states stacked, y of shape (B n,), to ``f`` at them, (B n,).
            ``u`` is checked here, once; each call checks only that ``f`` is finite (the
            integrator's states are float arrays of the right shape already), which is what
            :meth:`field` gives at a third of its cost per call on the verification's batches
            of several hundred states.

        Raises
        ------
        InvalidInputError
            From ``fun`` when ``f`` returns NaN or infinity, as :meth:`field` does.
        """
        u = as_finite_array(u, "u", (None, self._m))
        count, n = u.shape[0], self._n

        def fun(_: float, y: np.ndarray) -> np.ndarray:
            value = self._eval(y.reshape(count, n), u, finite=False)
            if not np.isfinite(value).all():
                raise InvalidInputError("Expected `f(x, u)` to be finite, got NaN or infinity.")
            return value.reshape(-1)

        return fun

    def step(self, x: object, u: object, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One interval of the discrete map and its Jacobians, for a batch.

        Parameters
        ----------
        x : array_like, shape (B, n)
            States at the start of the interval.
        u : array_like, shape (B, m)
            Controls held over it.
        dt : float
            Interval, s.

        Returns
        -------
        x_next : numpy.ndarray, shape (B, n)
        A : numpy.ndarray, shape (B, n, n)
            ``d x_next / d x``.
        B : numpy.ndarray, shape (B, n, m)
            ``d x_next / d u``.
        """
        x = as_finite_array(x, "x", (None, self._n))
        u = as_finite_array(u, "u", (x.shape[0], self._m))
        dt = as_positive_float(dt, "dt")
        return self._step(x, u, dt)

    def _step(self, x: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
        n, m = self._n, self._m
        h = dt / self._substeps
        A = np.broadcast_to(np.eye(n), (x.shape[0], n, n)).copy()
        B = np.zeros((x.shape[0], n, m))
        for _ in range(self._substeps):
            x, Sx, Su = self._rk4_step_with_derivative(x, u, h)
            A = Sx @ A
            B = Sx @ B + Su
        return x, A, B

    # Checks and evaluation of the user's functions.

    def _check_rollout(
        self, x0: object, u: object, dt: object
    ) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """Validate and broadcast to ``x0`` (M, n) and ``u`` (M, N, m)."""
        dt = as_positive_float(dt, "dt")
        x0 = as_finite_array(x0, "x0")
        u = as_finite_array(u, "u")
        if x0.ndim not in (1, 2) or x0.shape[-1] != self._n:
            raise InvalidInputError(
                f"Expected `x0` to have shape ({self._n},) or (M, {self._n}), got {x0.shape}."
            )
        if u.ndim not in (2, 3) or u.shape[-1] != self._m or u.shape[-2] < 1:
            raise InvalidInputError(
                f"Expected `u` to have shape (N, {self._m}) or (M, N, {self._m}) with N >= 1, "
                f"got {u.shape}."
            )
        batched = x0.ndim == 2 or u.ndim == 3
        M = u.shape[0] if u.ndim == 3 else x0.shape[0] if x0.ndim == 2 else 1
        if x0.ndim == 2 and x0.shape[0] != M:
            raise InvalidInputError(
                f"Expected `x0` to have {M} rows to match `u`, got shape {x0.shape}."
            )
        x0 = np.broadcast_to(x0, (M, self._n))
        u = np.broadcast_to(u, (M, *u.shape[-2:]))
        return x0, u, dt, batched

    def _eval(self, x: np.ndarray, u: np.ndarray, finite: bool = True) -> np.ndarray:
        """``f`` on a batch: x (B, n), u (B, m) -> (B, n)."""
        if self._vectorized:
            value = np.asarray(self._f(x, u), dtype=float)
            if value.shape != (x.shape[0], self._n):
                raise InvalidInputError(
                    f"Expected `f(x, u)` (vectorized: x of shape {x.shape}, u of shape "
                    f"{u.shape}) to return shape {(x.shape[0], self._n)}, got {value.shape}."
                )
        else:
            rows = []
            for xi, ui in zip(x, u, strict=True):
                row = np.asarray(self._f(xi, ui), dtype=float)
                if row.shape != (self._n,):
                    got = "a scalar" if row.ndim == 0 else f"shape {row.shape}"
                    raise InvalidInputError(
                        f"Expected `f(x, u)` (x of shape ({self._n},), u of shape ({self._m},)) "
                        f"to return the state derivative, shape ({self._n},), got {got}."
                    )
                rows.append(row)
            value = np.array(rows)
        if not finite:
            return value
        return as_finite_array(value, "f(x, u)", (x.shape[0], self._n))

    def _eval_jacobian(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(df/dx (B, n, n), df/du (B, n, m))`` on a batch."""
        B, n, m = x.shape[0], self._n, self._m
        if self._jacobian is None:
            return self._finite_difference_jacobian(x, u)
        if self._vectorized:
            Fx, Fu = self._jacobian(x, u)
        else:
            pairs = [self._jacobian(xi, ui) for xi, ui in zip(x, u, strict=True)]
            Fx = np.array([np.asarray(p[0], dtype=float) for p in pairs])
            Fu = np.array([np.asarray(p[1], dtype=float) for p in pairs])
        Fx = as_finite_array(Fx, "jacobian(x, u)[0]", (B, n, n))
        Fu = as_finite_array(Fu, "jacobian(x, u)[1]", (B, n, m))
        return Fx, Fu

    def _finite_difference_jacobian(
        self, x: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        B, n, m = x.shape[0], self._n, self._m
        z = np.concatenate([x, u], axis=1)  # (B, n + m)
        step = FD_STEP * np.maximum(1.0, np.abs(z))  # (B, n + m)
        offsets = np.eye(n + m)[:, None, :] * step[None]  # (n + m, B, n + m)
        points = np.concatenate([z[None] + offsets, z[None] - offsets]).reshape(-1, n + m)
        values = self._eval(points[:, :n], points[:, n:]).reshape(2, n + m, B, n)
        # Divide by the realised step, which differs from `step` by rounding.
        realised = (z[None] + offsets - (z[None] - offsets))[np.arange(n + m), :, np.arange(n + m)]
        derivative = (values[0] - values[1]) / realised[:, :, None]  # (n + m, B, n)
        derivative = np.transpose(derivative, (1, 2, 0))  # (B, n, n + m)
        return derivative[:, :, :n], derivative[:, :, n:]

    # RK4 recursion and its derivative.

    def _rollout(self, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        M, N = u.shape[:2]
        X = np.empty((M, N + 1, self._n))
        X[:, 0] = x0
        h = dt / self._substeps
        x = x0.copy()
        for i in range(N):
            ui = u[:, i]
            try:
                for _ in range(self._substeps):
                    k1 = self._eval(x, ui)
                    k2 = self._eval(x + 0.5 * h * k1, ui)
                    k3 = self._eval(x + 0.5 * h * k2, ui)
                    k4 = self._eval(x + h * k3, ui)
                    x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            except InvalidInputError as exc:  # where, and the likely cause: RK4 unstable
                raise InvalidInputError(
                    f"{str(exc).rstrip('.')} in interval {i} of the RK4 rollout (the state's "
                    f"largest component {float(np.abs(x).max()):.3g}); if it grew without "
                    f"bound, the step dt / substeps = {h:.3g} s is too long for these dynamics: "
                    "raise `substeps` or shorten `dt`."
                ) from exc
            X[:, i + 1] = x
        return X

    def _linearize(self, x0: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        M, N = u.shape[:2]
        n, m = self._n, self._m
        X = np.empty((M, N + 1, n))
        X[:, 0] = x0
        D = np.zeros((M, N + 1, n, N, m))
        x = x0.copy()
        for i in range(N):
            # d x_{i+1} / d x_i and d x_{i+1} / d u_i over the interval
            x, Ax, Bu = self._step(x, u[:, i], dt)
            X[:, i + 1] = x
            D[:, i + 1] = (Ax @ D[:, i].reshape(M, n, N * m)).reshape(M, n, N, m)
            D[:, i + 1, :, i, :] = Bu
        return X, D

    def _rk4_step_with_derivative(
        self, x: np.ndarray, u: np.ndarray, h: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One RK4 step and its derivatives w.r.t. the state (B, n, n) and control (B, n, m)."""
        n = self._n
        eye = np.eye(n)
        stages = []
        dkx_prev = np.zeros((x.shape[0], n, n))
        dku_prev = np.zeros((x.shape[0], n, self._m))
        k_prev = np.zeros_like(x)
        for weight in (0.0, 0.5, 0.5, 1.0):
            xs = x + weight * h * k_prev
            k = self._eval(xs, u)
            Fx, Fu = self._eval_jacobian(xs, u)
            # k = f(x + c h k_prev, u): chain rule through the stage point.
            dkx = Fx @ (eye + weight * h * dkx_prev)
            dku = Fx @ (weight * h * dku_prev) + Fu
            stages.append((k, dkx, dku))
            k_prev, dkx_prev, dku_prev = k, dkx, dku
        weights = (1.0, 2.0, 2.0, 1.0)
        x_next = x + (h / 6.0) * sum(w * s[0] for w, s in zip(weights, stages, strict=True))
        Sx = eye + (h / 6.0) * sum(w * s[1] for w, s in zip(weights, stages, strict=True))
        Su = (h / 6.0) * sum(w * s[2] for w, s in zip(weights, stages, strict=True))
        return x_next, Sx, Su
