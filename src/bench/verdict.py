r"""Verdicts of ``rgocp bench``: each answer against a reference of a known program, fairly.

Two answers of the convex RG-OCP are comparable only when they solved the same program, and
the backends do not all solve the same one. The certified families (``cvxpy``, ``qp``,
``conic``, and the IPOPT baseline ``nlp``, always in the sampled form) give the solver every
row tightened by the declared relative margin ``tau``
(:data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`, written to ``result.json`` as
``certificate.margin``), so that an answer within the solver's tolerance still satisfies the
exact rows; a program posed without it (IPOPT's before the certification gate, a user's own)
solves the margin-free program. A tighter program costs more: to first order its optimum is

.. math:: J_\tau = J_0 + \tau \lambda^T s

with ``lambda`` the multipliers of the tightened rows and ``s`` their scales, so judging a
certified answer against a margin-free optimum at the solver tolerance alone condemns it.

The rules, for an answer ``a`` posed with margin ``tau_a``. A *feasible* answer is solved with
a residual within :data:`TOL_RESIDUAL`; each margin's *reference* is its consensus answer: the
feasible answer with the most others of the same margin within the cost tolerance of it (the
most accurate backend, then the cheapest, among equals), so that one answer that undercuts the
optimum by violating its rows within the residual tolerance cannot make every other answer
look wrong.

1. Against its own margin's reference, unless ``a`` is that reference (then only by rule 2, or
   against the next in consensus when the run has no other margin): the same program, so the
   two agree to ``epsilon_a + epsilon_r``, the two backends' declared cost tolerances
   (:func:`cost_tolerance`: :data:`TOL_COST` unless :data:`COST_TOLERANCES` says otherwise),
   and to :data:`TOL_U` in the controls (N: the optimum's ``u`` is unique, the cost being
   strictly convex in it).
2. Against the reference of the nearest other margin ``tau_r``, when the run has one (so that
   a fault every backend of one family shares, a wrong formulation, shows against the other
   family): the cost window widens by the margin's price on the side the tightening moves the
   optimum, the relative difference ``(J_a - J_r) / |J_r|`` must lie in

   .. math:: [-\epsilon - \kappa (\tau_r - \tau_a)^+,\ \epsilon + \kappa (\tau_a - \tau_r)^+]

   with ``epsilon = epsilon_a + epsilon_r`` and ``kappa`` = :data:`MARGIN_ELASTICITY`, a bound
   on the relative price per unit margin, ``lambda^T s / J``. ``kappa`` is not a theorem: it is
   a measured elasticity with a safety factor (the table in its docstring).
3. Across margins the controls differ by the margin's effect, bounded by strong convexity: if
   ``z_r`` is optimal for the looser program and ``z_a`` feasible for it, the cost's exact
   quadratic expansion and the optimality of ``z_r`` give ``J_a - J_r >= (w_u / 2)
   |u_a - u_r|_2^2``; so ``max |u_a - u_r| <= TOL_U + sqrt(2 |J_a - J_r| / w_u)``.

A row names its reference (its own margin's, else the other's) and, when a margin-free answer
is in the run, its relative cost difference from that one (``margin-free diff``): the price of
the certificate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..ocp.containment import CERTIFICATE_MARGIN
from ..ocp.problem import RGOCP
from ..ocp.registry import get_backend
from ..ocp.resolve import Answer

__all__ = [
    "COST_TOLERANCES",
    "MARGINS",
    "MARGIN_ELASTICITY",
    "SOLVED_FORM",
    "TOL_COST",
    "TOL_RESIDUAL",
    "TOL_U",
    "Candidate",
    "Verdict",
    "cost_tolerance",
    "declared_margin",
    "judge",
    "solved_form",
]

#: Largest constraint violation of a verified answer, in the constraint's units (N, m, m/s).
TOL_RESIDUAL = 1e-6
#: Largest relative cost difference of a verified answer from a reference of the same program:
#: the accuracy the registry's settings give every backend (interior points meet their rows to
#: about 1e-9, OSQP at 1e-7, SCS at 1e-8).
TOL_COST = 1e-6
#: Largest control difference from a reference of the same program, N.
TOL_U = 1e-4
#: Declared relative cost accuracy of the backends that do not meet :data:`TOL_COST`: OSQP at
#: the registry's ``eps_abs = 1e-7`` (ADMM, its polish step failing on these degenerate
#: programs) ends up to 1.8e-6 off the interior points' optimum on the paper scenario at 30:32.
COST_TOLERANCES: dict[str, float] = {"qp:osqp": 1e-5}

#: Declared relative margin of each family's rows, as ``result.json``'s ``certificate.margin``.
#: Every family tightens every row by it: the IPOPT baseline too, since its answers pass the
#: same exact re-check (:mod:`rgocp.ocp.assemble`), which a margin-free optimum fails by its
#: tolerance. A family missing here is an error of this table, not a silent 0; answers of
#: different margins (another release, a user's own) are still judged by rule 2.
MARGINS: dict[str, float] = {
    "cvxpy": CERTIFICATE_MARGIN,
    "qp": CERTIFICATE_MARGIN,
    "conic": CERTIFICATE_MARGIN,
    "nlp": CERTIFICATE_MARGIN,
}

#: Families that pose one containment form whatever the problem asks (IPOPT: the paper's
#: sampled form, with ``Lambda``); the others solve ``problem.containment``.
SOLVED_FORM: dict[str, str] = {"nlp": "sampled"}

#: Bound on the relative price of the margin per unit margin, ``(J_tau - J_0) / (tau J_0)``.
#: Measured (qp:piqp for sampled and facets, cvxpy:clarabel for exact, margins 0, 1e-6, 1e-5;
#: the price is linear in ``tau`` to three digits):
#:
#: ============  ========  =======  ======  =====
#: scenario      N:M       sampled  facets  exact
#: ============  ========  =======  ======  =====
#: paper         30:32     0.71     0.70    0.62
#: paper         100:64    0.68     0.64    0.62
#: paper_prism   30:32     2.36     2.36    2.19
#: paper_prism   100:64    2.37     2.37    2.17
#: HCW (paper)   30:32     0.70     0.70    0.62
#: HCW (paper)   100:64    0.68     0.65    0.62
#: ============  ========  =======  ======  =====
#:
#: 10 is four times the largest; it still tells a 3e-4 error (ProxQP at qpsolvers' default
#: tolerance) from the 2.4e-6 a 1e-6 margin costs.
MARGIN_ELASTICITY = 10.0


def declared_margin(backend: str) -> float:
    """The relative margin by which ``backend``'s rows are tightened (0 for the baseline).

    Raises
    ------
    KeyError
        For a family missing from :data:`MARGINS` (an error of the table).
    """
    family = get_backend(backend).family
    if family not in MARGINS:
        raise KeyError(f"MARGINS has no entry for the {family!r} family of {backend!r}.")
    return MARGINS[family]


def cost_tolerance(backend: str) -> float:
    """The relative cost accuracy ``backend`` declares (:data:`COST_TOLERANCES`, else
    :data:`TOL_COST`)."""
    return COST_TOLERANCES.get(get_backend(backend).name, TOL_COST)


def solved_form(backend: str, problem: RGOCP) -> str:
    """The containment form ``backend`` solves for ``problem``."""
    return SOLVED_FORM.get(get_backend(backend).family, problem.containment)


@dataclass(frozen=True)
class Candidate:
    """What a backend returned, as the verdict needs it.

    Attributes
    ----------
    backend : str
        Registry name.
    status : str
        The result's status (``"solved"``, ...).
    answer : Answer or None
        The raw point.
    residual : float
        Largest constraint violation of the answer (:func:`~rgocp.ocp.residuals.residuals`).
    worst : str
        The family of that violation.
    margin : float
        The row's declared margin (:func:`declared_margin`).
    """

    backend: str
    status: str
    answer: Answer | None
    residual: float
    worst: str
    margin: float

    @property
    def feasible(self) -> bool:
        """Solved, with an answer whose residual is within :data:`TOL_RESIDUAL`."""
        return self.answer is not None and self.status == "solved" and self.residual <= TOL_RESIDUAL


@dataclass(frozen=True)
class Verdict:
    """The judgement of one candidate.

    Attributes
    ----------
    verified : {"yes", "no", "WRONG"}
        ``"no"``: not solved; ``"WRONG"``: solved but a check fails.
    reference : str
        The backend whose answer it was compared with: its own margin's reference, else the
        other margin's (its own name when it is the only feasible answer; empty without an
        answer).
    cost_diff : float
        ``(J - J_ref) / |J_ref|``.
    cost_window : tuple of float
        The allowed range of ``cost_diff``.
    u_diff, u_tol : float
        ``max |u - u_ref|`` and its bound, N.
    cross : str
        The other margin's reference it was also checked against (empty without one).
    margin_free_diff : float
        Relative cost difference from the cheapest feasible margin-free answer (NaN without
        one).
    failures : tuple of str
        What failed, in words.
    """

    verified: str
    reference: str = ""
    cost_diff: float = math.nan
    cost_window: tuple[float, float] = (math.nan, math.nan)
    u_diff: float = math.nan
    u_tol: float = math.nan
    margin_free_diff: float = math.nan
    cross: str = ""
    failures: tuple[str, ...] = ()


def judge(problem: RGOCP, candidates: Sequence[Candidate]) -> list[Verdict]:
    """Judge every candidate of one program family (one problem, one containment form).

    Parameters
    ----------
    problem : RGOCP
        The problem every candidate solved (its cost weights define ``J``).
    candidates : sequence of Candidate

    Returns
    -------
    list of Verdict
        One per candidate, in order; see the module docstring for the rules.
    """
    cost = {id(c): problem.cost(c.answer.u, c.answer.R) for c in candidates if c.answer}
    ranked: dict[float, list[Candidate]] = {}
    for c in candidates:
        if c.feasible:
            ranked.setdefault(c.margin, []).append(c)
    for margin, group in ranked.items():
        ranked[margin] = _by_consensus(group, cost)
    margin_free = ranked[0.0][0] if 0.0 in ranked else None
    out = []
    for c in candidates:
        if c.answer is None:
            out.append(Verdict("no"))
            continue
        J = cost[id(c)]
        failures = []
        if not c.residual <= TOL_RESIDUAL:
            failures.append(f"{c.worst} violated by {c.residual:.1e}")
        own = ranked.get(c.margin, [])
        others = [m for m in ranked if m != c.margin]
        cross = ranked[min(others, key=lambda m: abs(m - c.margin))][0] if others else None
        # The reference itself is judged by the other margin's; without one, by its next peer.
        peer = own[0] if own and own[0] is not c else None
        if peer is None and cross is None:
            peer = next((r for r in own if r is not c), None)
        checks = [r for r in (peer, cross) if r is not None]
        fields: dict[str, object] = {}
        for r in checks:
            diff, window, u_diff, u_tol = _compare(problem, c, r, J, cost[id(r)])
            if not window[0] <= diff <= window[1]:
                failures.append(
                    f"cost off {r.backend}'s by {diff:.1e} (allowed {window[0]:.1e} to "
                    f"{window[1]:.1e})"
                )
            if not u_diff <= u_tol:
                failures.append(f"u off {r.backend}'s by {u_diff:.1e} N (allowed {u_tol:.1e})")
            if r is checks[0]:
                fields = {
                    "reference": r.backend,
                    "cost_diff": diff,
                    "cost_window": window,
                    "u_diff": u_diff,
                    "u_tol": u_tol,
                }
        if not checks and own:
            fields = {"reference": c.backend, "cost_diff": 0.0, "u_diff": 0.0}
        if cross is not None:
            fields["cross"] = cross.backend
        if margin_free is not None:
            J0 = cost[id(margin_free)]
            fields["margin_free_diff"] = float((J - J0) / max(abs(J0), 1e-12))
        verified = "no" if c.status != "solved" else ("WRONG" if failures else "yes")
        out.append(Verdict(verified, failures=tuple(failures), **fields))  # type: ignore[arg-type]
    return out


def _compare(
    problem: RGOCP, c: Candidate, r: Candidate, J: float, J_ref: float
) -> tuple[float, tuple[float, float], float, float]:
    """Cost difference, its window, control difference and its bound of ``c`` against ``r``."""
    diff = (J - J_ref) / max(abs(J_ref), 1e-12)
    eps = cost_tolerance(c.backend) + cost_tolerance(r.backend)
    shift = c.margin - r.margin
    window = (
        -(eps + MARGIN_ELASTICITY * max(0.0, -shift)),
        eps + MARGIN_ELASTICITY * max(0.0, shift),
    )
    u_diff = float(np.max(np.abs(c.answer.u - r.answer.u)))
    u_tol = TOL_U
    if shift != 0.0:
        u_tol += math.sqrt(2.0 * abs(J - J_ref) / problem.control_weight)
    return float(diff), window, u_diff, u_tol


def _by_consensus(group: list[Candidate], cost: dict[int, float]) -> list[Candidate]:
    """``group`` ordered by how many others agree with each within the cost tolerances (most
    first), then by declared accuracy, then by cost: its first is the margin's reference."""

    def agreeing(c: Candidate) -> int:
        J = cost[id(c)]
        return sum(
            abs(cost[id(o)] - J)
            <= (cost_tolerance(c.backend) + cost_tolerance(o.backend)) * max(abs(J), 1e-12)
            for o in group
            if o is not c
        )

    return sorted(group, key=lambda c: (-agreeing(c), cost_tolerance(c.backend), cost[id(c)]))
