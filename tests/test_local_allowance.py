"""Step 1a of rgocp.reach.local_bounds (the integration allowance of the variations R, Phi, P,
X) against an independent reference: the same variational equations, written here in their
matrix form (not local_bounds' rearranged field), integrated in numpy.longdouble (64-bit
mantissa) by Gragg-Bulirsch-Stoer extrapolation on fixed steps, its convergence checked by
halving the steps; nothing of rgocp's integration or of scipy's solve_ivp."""

import itertools

import numpy as np
import pytest
from reference import hat

from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.reach import local_bounds as lb

LD = np.longdouble
SEPARATRIX = [np.sqrt(2.0) - 1.0, 1.0, np.sqrt(2.0)]
PAPER = [29.2, 30.0, 38.4]


def _cross(a, b):
    """``np.cross(a, b, axis=1)`` for arrays (k, 3, ...) that broadcast, by the same products
    and differences in the same order (bit for bit np.cross's: each product rounded, then the
    difference), without np.cross's axis moves: on the reference's few samples those moves were
    three quarters of the field's time."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _field(Jinv, h, K, DK):
    """``y' = F(y)`` for ``y = (R, Phi, P, X)`` flattened per sample (K, 9 + 9 + 3n + 3n^2):
    ``R' = hat(N h) R``, ``Phi' = A Phi``, ``P' = A P + N K``, ``X[u, v]' = A X[u, v] +
    [hat(P u), N] (h x P v + K v) + N (K u x P v) + N DK[u, v]``, ``N = R J^-1 R^T``,
    ``A = N hat(h)``."""
    n = K.shape[2]
    H = hat(h)

    def f(y):
        k = y.shape[0]
        R, Phi = y[:, :9].reshape(k, 3, 3), y[:, 9:18].reshape(k, 3, 3)
        P, X = y[:, 18 : 18 + 3 * n].reshape(k, 3, n), y[:, 18 + 3 * n :].reshape(k, 3, n, n)
        N = R @ Jinv @ np.swapaxes(R, 1, 2)
        A = N @ H
        w = np.einsum("kij,kj->ki", N, h)
        Wv = _cross(h[:, :, None], P) + K  # h x P v + K v, (k, 3, v)
        Pu, Pv = P[:, :, :, None], P[:, :, None, :]
        commutator = _cross(Pu, (N @ Wv)[:, :, None, :]) - np.einsum(
            "kij,kjuv->kiuv", N, _cross(Pu, Wv[:, :, None, :])
        )
        g = commutator + np.einsum("kij,kjuv->kiuv", N, _cross(K[:, :, :, None], Pv))
        g += np.einsum("kij,kjuv->kiuv", N, DK)
        dX = np.einsum("kij,kjuv->kiuv", A, X) + g
        parts = (hat(w) @ R, A @ Phi, A @ P + N @ K, dX)
        return np.concatenate([p.reshape(k, -1) for p in parts], axis=1)

    return f


def _gbs_step(f, y, H, columns):
    """One extrapolated step: modified midpoint with 2, 4, ..., 2 columns substeps, Aitken-Neville
    in ``h^2``."""
    counts = [2 * (j + 1) for j in range(columns)]
    fy, rows = f(y), []
    for j, count in enumerate(counts):
        h = H / count
        z0, z1 = y, y + h * fy
        for _ in range(count - 1):
            z0, z1 = z1, z0 + 2 * h * f(z1)
        row = [z1]
        for m in range(1, j + 1):
            ratio = LD(counts[j]) / LD(counts[j - m])
            row.append(row[m - 1] + (row[m - 1] - rows[j - 1][m - 1]) / (ratio * ratio - 1))
        rows.append(row)
    return rows[-1][-1]


def _inverse(M):
    """Inverses of 3x3 matrices (..., 3, 3) in longdouble by the adjugate (numpy.linalg has no
    longdouble; Phi is ill-conditioned near the separatrix, so its float64 inverse is no
    reference)."""
    a = np.moveaxis(M, (-2, -1), (0, 1))
    adj = np.empty_like(a)
    for i in range(3):
        for j in range(3):
            r, c = [k for k in range(3) if k != j], [k for k in range(3) if k != i]
            minor = a[r[0], c[0]] * a[r[1], c[1]] - a[r[0], c[1]] * a[r[1], c[0]]
            adj[i, j] = minor if (i + j) % 2 == 0 else -minor
    det = a[0, 0] * adj[0, 0] + a[0, 1] * adj[1, 0] + a[0, 2] * adj[2, 0]
    return np.moveaxis(adj / det, (0, 1), (-2, -1))


def reference(inertia, R0, h, K, P0, X0, DK, times, step, columns=12):
    """``(R, Phi, P, X, Phi^-1)`` at ``times`` (K, T, ...), float64, from steps of at most
    ``step`` s."""
    # A diagonal inertia (numpy.linalg has no longdouble): its inverse entry by entry.
    Jinv = np.diag(1 / np.diag(np.asarray(inertia, LD)))
    f = _field(Jinv, *(np.asarray(a, LD) for a in (h, K, DK)))
    count, n = K.shape[0], K.shape[2]
    parts = (R0, np.broadcast_to(np.eye(3), (count, 3, 3)), P0, X0)
    y = np.concatenate([np.asarray(p, LD).reshape(count, -1) for p in parts], axis=1)
    out = [y]
    for t0, t1 in itertools.pairwise(times):
        steps = max(1, int(np.ceil((t1 - t0) / step - 1e-9)))
        H = (LD(t1) - LD(t0)) / steps
        for _ in range(steps):
            y = _gbs_step(f, y, H, columns)
        out.append(y)
    Y = np.stack(out, 1)
    T = len(times)
    inverse = _inverse(Y[..., 9:18].reshape(count, T, 3, 3)).astype(float)
    Y = Y.astype(float)
    return (
        Y[..., :9].reshape(count, T, 3, 3),
        Y[..., 9:18].reshape(count, T, 3, 3),
        Y[..., 18 : 18 + 3 * n].reshape(count, T, 3, n),
        Y[..., 18 + 3 * n :].reshape(count, T, 3, n, n),
        inverse,
    )


def _rate_motions(moments, omega, radius, horizon, points=6):
    """The body-frame rate motions of local_bounds' step 8 (a): the centre and ``points`` rates
    on the sphere of ``radius``, on a grid of ``horizon / 0.25`` rad of turn or 1 s."""
    body = RigidBody(np.diag(moments), omega, omega_frame="body", omega_radius=radius)
    rates = np.concatenate([np.zeros((1, 3)), radius * sphere_cover(points)[0]]) + body.omega
    speed = float(np.linalg.norm(omega))
    times = np.linspace(0.0, horizon, int(np.ceil(horizon * max(1.0, speed / 0.25))) + 1)
    count, J = len(rates), body.inertia
    inputs = (
        np.broadcast_to(np.eye(3), (count, 3, 3)).copy(),
        rates @ J.T,
        np.broadcast_to(J, (count, 3, 3)).copy(),
        np.zeros((count, 3, 3)),
        np.zeros((count, 3, 3, 3)),
        np.zeros((count, 3, 3, 3)),
    )
    return body, inputs, times


def _frobenius(M, axes):
    return np.sqrt((M * M).sum(axis=axes))


def _true_errors(var, ref, inverse=None):
    R, Phi, P, X, Phi_inv = ref
    inverse = np.linalg.inv(var.Phi) if inverse is None else inverse
    return {
        "R": _frobenius(var.R - R, (-2, -1)),
        "Phi": _frobenius(var.Phi - Phi, (-2, -1)),
        "Phi_inv": _frobenius(inverse - Phi_inv, (-2, -1)),
        "P": _frobenius(var.P - P, (-2, -1)),
        "X": _frobenius(var.X - X, (-3, -2, -1)),
    }


def _check_against_reference(moments, omega, radius, horizon, points=6):
    body, inputs, times = _rate_motions(moments, omega, radius, horizon, points)
    var = lb.sample_variations(body.inertia, *inputs, times)
    W = float(np.linalg.norm(omega)) * np.sqrt(max(moments) / min(moments))
    ref = reference(body.inertia, *inputs, times, step=0.3 / W)
    # The reference is one: halving its steps moves it by far less than the error measured.
    finer = reference(body.inertia, *inputs, times, step=0.15 / W)
    true = _true_errors(var, ref)
    moved = _true_errors(var._replace(R=ref[0], Phi=ref[1], P=ref[2], X=ref[3]), finer, ref[4])
    # Only where it is one is the reference compared with (it moves by under a fifth of the
    # error measured when its steps are halved; Phi^-1 near the separatrix, |Phi| 6e3 and its
    # inverse ill-conditioned, moves as much as the error), and what it moves is added to the
    # error measured (the reference's own error, pessimistically).
    established = {key for key in true if moved[key].max() < 0.2 * true[key].max()}
    assert {"R", "Phi", "P", "X"} <= established
    return body, times, var, ref, {key: true[key] + moved[key] for key in established}


def _norm_bounds_hold(var, ref, grasp, with_kernel=True):
    """Every norm of local_bounds' _block_norms bounds the reference's (the property used)."""
    norms = lb._block_norms(var, [slice(0, 3)], float(np.linalg.norm(grasp)), grasp)
    exact = var._replace(R=ref[0], Phi=ref[1], P=ref[2], X=ref[3])
    P = np.linalg.norm(exact.P, 2, axis=(-2, -1))
    smin = np.linalg.svd(exact.P, compute_uv=False)[..., -1]
    bil = np.sqrt((np.linalg.norm(exact.X, 2, axis=(-2, -1)) ** 2).sum(-1))
    df = np.linalg.norm(lb.so3.hat(-(exact.R @ grasp)) @ exact.P, 2, axis=(-2, -1))
    last = exact.Phi[:, -1, None] @ ref[4]  # the kernel's last row, Phi(t_T) Phi(t_m)^-1
    kernel = np.linalg.norm(last, 2, axis=(-2, -1))
    out = {
        "P": bool(np.all(norms["P"][..., 0] >= P)),
        "smin": bool(np.all(norms["smin"] <= smin)),
        "bil": bool(np.all(norms["bil"][..., 0, 0] >= bil)),
        "df": bool(np.all(norms["df"][..., 0] >= df)),
    }
    if with_kernel:  # where the reference's Phi^-1 is one
        out["kernel"] = bool(np.all(norms["kernel"][:, -1] >= kernel))
    return out


def test_allowance_bounds_the_true_error_on_a_table_motion():
    # "body, rate radius 0.02" (the paper's target with a body-frame rate ball), 30 s.
    _, _, var, ref, true = _check_against_reference(PAPER, [0.0, 0.0698, 0.0], 0.02, 30.0)
    assert "Phi_inv" in true  # the reference is one for every quantity on this motion
    for key, error in true.items():
        allowed = getattr(var.error, key)
        assert np.all(error <= allowed), key
        # The test can fail: the allowance is within a factor 12 of the true error (10 the
        # safety factor), so an allowance 20 times smaller is exceeded.
        assert np.any(error > allowed / 20), key
    grasp = np.array([1.0, 0.0, 0.0])
    assert all(_norm_bounds_hold(var, ref, grasp, "Phi_inv" in true).values())


@pytest.mark.slow
@pytest.mark.parametrize(
    "moments, omega, horizon",
    [
        (SEPARATRIX, [1e-3, 1.0, 1e-3], 30.0),  # near the separatrix of the polhodes
        (PAPER, [0.2, 1.0, 0.1], 100.0),  # "fast body rate 1 rad/s, 100 s" with a rate ball
    ],
)
def test_the_constants_were_exceeded_and_the_allowance_holds(moments, omega, horizon):
    _, _, var, ref, true = _check_against_reference(moments, omega, 0.005, horizon, points=4)
    # The red team's finding: the computed P is off by more than the absolute 1e-6 that
    # sigma_min(P_xi) was lowered by (2.4e-6 and 4.4e-6 measured), so Weyl's inequality no
    # longer gave a bound with the constant (on these motions the computed sigma_min still
    # happened to stay above the exact one less 1e-6: the error was not along it).
    assert true["P"].max() > lb._ABSOLUTE_ALLOWANCE
    for key, error in true.items():
        assert np.all(error <= getattr(var.error, key)), key
    grasp = np.array([1.0, 0.0, 0.0])
    assert all(_norm_bounds_hold(var, ref, grasp, "Phi_inv" in true).values())


def test_a_too_small_safety_factor_is_caught(monkeypatch):
    # The allowance at a thousandth of its safety factor (1e-2 times the estimated error) is
    # below the true error: the comparison with the reference catches it.
    body, inputs, times = _rate_motions(PAPER, [0.0, 0.0698, 0.0], 0.02, 30.0)
    monkeypatch.setattr(lb, "ESTIMATE_SAFETY", 1e-2)
    var = lb.sample_variations(body.inertia, *inputs, times)
    W = 0.0698 * np.sqrt(PAPER[2] / PAPER[0])
    true = _true_errors(var, reference(body.inertia, *inputs, times, step=0.3 / W))
    assert any(np.any(error > getattr(var.error, key)) for key, error in true.items())


def test_the_floor_is_the_constants_bit_for_bit():
    # Where step 1a's allowance is within the constants' (the paper's target), every norm is the
    # constants' expression unchanged: the pads do not move by a bit.
    body, inputs, times = _rate_motions(PAPER, [0.0, 0.0698, 0.0], 0.005, 30.0)
    var = lb.sample_variations(body.inertia, *inputs, times)
    grasp = np.array([1.0, 0.0, 0.0])
    norms = lb._block_norms(var, [slice(0, 3)], 1.0, grasp)
    floor = lb.RELATIVE_ALLOWANCE, lb._ABSOLUTE_ALLOWANCE
    P = lb.largest_singular_value(var.P) * (1.0 + floor[0]) + floor[1]
    np.testing.assert_array_equal(norms["P"][..., 0], P)
    _, smin = lb.singular_extremes(var.P)
    np.testing.assert_array_equal(norms["smin"], smin - floor[1])
    bil = np.sqrt((lb._spectral(var.X) ** 2).sum(-1)) + floor[1]
    np.testing.assert_array_equal(norms["bil"][..., 0, 0], bil)


def test_an_allowance_beyond_its_limit_fails_closed(monkeypatch):
    body, inputs, times = _rate_motions(PAPER, [0.0, 0.0698, 0.0], 0.005, 30.0)
    monkeypatch.setattr(lb, "ALLOWANCE_LIMIT", 1e-14)  # below the estimated relative error
    var = lb.sample_variations(body.inertia, *inputs, times)
    assert np.isinf(var.error.P[:, -1]).all()
    norms = lb._block_norms(var, [slice(0, 3)], 1.0, np.array([1.0, 0.0, 0.0]))
    assert np.isinf(norms["P"][:, -1]).all() and np.all(norms["smin"][:, -1] == -np.inf)
    assert np.isinf(norms["kernel"][:, -1, 0]).all()
    # ... and the envelopes of step 6 are infinite there: no pad certifies it.
    c = lb._Constants(
        29.2, 1 / 29.2 - 1 / 38.4, np.zeros((1, 1)), np.zeros((1, 1, 1)), np.zeros(1), 0.0
    )
    q = lb._envelopes(var, norms, c, times, np.array([0.001]), 1.0)[0]
    assert np.isinf(q[:, -1]).all()


def test_without_the_estimate_every_norm_is_infinite():
    body, inputs, times = _rate_motions(PAPER, [0.0, 0.0698, 0.0], 0.005, 10.0)
    var = lb.sample_variations(body.inertia, *inputs, times, estimate=False)
    assert var.error is None
    norms = lb._block_norms(var, [slice(0, 3)], 1.0, np.array([1.0, 0.0, 0.0]))
    assert np.isinf(norms["P"]).all() and np.isinf(norms["bil"]).all()


def test_every_norm_takes_its_allowance_where_above_the_floor():
    # An allowance far above the constants (1e-3 on R, Phi, Phi^-1, P and X) must widen every
    # norm of _block_norms by what step 1a says: a norm that ignored it would fail here.
    body, inputs, times = _rate_motions(PAPER, [0.0, 0.0698, 0.0], 0.005, 10.0)
    var = lb.sample_variations(body.inertia, *inputs, times)
    e = 1e-3
    wide = var._replace(error=lb.Allowance(*(np.full_like(a, e) for a in var.error)))
    grasp = np.array([1.0, 0.0, 0.0])
    norms = lb._block_norms(wide, [slice(0, 3)], 1.0, grasp)
    P = lb.largest_singular_value(var.P)
    assert np.all(norms["P"][..., 0] >= P + e)
    assert np.all(norms["smin"] <= lb.singular_extremes(var.P)[1] - e)
    df = lb.largest_singular_value(lb.so3.hat(-(var.R @ grasp)) @ var.P)
    assert np.all(norms["df"][..., 0] >= df + e * (1 + P))
    bil = np.sqrt((lb.largest_singular_value(var.X) ** 2).sum(-1))
    assert np.all(norms["bil"][..., 0, 0] >= bil + e)
    assert np.all(norms["quad"][..., 0, 0] >= e)
    # The kernel's diagonal Phi_j Phi_j^-1 = I: at least 1 + e (|Phi^-1| + |Phi|).
    diagonal = np.einsum("kjj->kj", norms["kernel"])
    assert np.all(diagonal >= 1 + 2 * e)
