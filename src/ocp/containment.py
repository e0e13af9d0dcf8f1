r"""The target's containment in the set the controls reach: three forms, for linear dynamics.

Containment uses constant offsets whatever ``offsets`` (a constant offset is one of the per-step
choices): with ``G`` the position rows of the constant-offset response at ``T`` (d, m,
:meth:`~rgocp.ocp.control_set.OffsetResponse.endpoint`), the endpoints are ``x_nom(T) + R G s``,
``|s| <= 1``, and the target set is ``Y = hull{p_i} ⊕ B(eps)`` (:class:`~rgocp.geometry.TargetSet`).

- :class:`ExactContainment`: when ``G`` has full row rank (``G G^+ = I``; ``G^+ z`` is the
  least-norm offset reaching ``z``) the endpoints fill the ellipsoid ``{y : |G^+ (y -
  x_nom(T))| <= R}``, so ``Y`` lies in it if ``|G^+ (p_i - x_nom(T))| + eps |G^+|_2 <= R`` for
  every hull vertex ``p_i``, the offset ``s = G^+ (y - x_nom(T)) / R`` reaching each point
  ``y`` of ``Y`` (a second-order cone row each; exact for ``G = g Q``, ``Q`` orthogonal, as
  for the double integrator; conservative by at most the eccentricity of ``G`` in the pad term).
- :class:`FacetContainment`: the sampled endpoints' polytope ``hull{G s_j}`` (inner to the
  ellipsoid) with facets ``a_f.z <= b_f``; ``Y ⊂ x_nom(T) + R hull{G s_j}`` iff
  ``h_Y(a_f) <= a_f.x_nom(T) + R b_f`` (support functions; a linear row per facet, so the
  program stays a QP).
- :class:`SampledContainment`: the paper's ``y_i = sum_j lambda_ij x_j(T)`` on the vertices of
  the target's outer polytope, linear in ``mu = R Lambda`` (``mu >= 0``, ``sum_j mu_ij = R``).

Every form is posed with a declared margin ``tau`` (relative, :data:`CERTIFICATE_MARGIN`): the
rows the solver sees are stricter than the guarantee by ``tau``, so that an answer within the
solver's tolerance still satisfies the exact rows. :meth:`Containment.check` re-evaluates the exact
condition from the answer (with the trajectory rolled out again, not the solver's states) and
gives the least-norm witness ``s_i = G^+ (p_i - x_nom(T)) / R`` of every vertex; a result is
certified only when that re-check holds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..geometry import TargetSet
from .control_set import endpoint_facets, least_norm_map, memo

if TYPE_CHECKING:  # cvxpy loads on use: the QP and conic paths never need it
    import cvxpy as cp

__all__ = [
    "CERTIFICATE_MARGIN",
    "CVXPY_MEMORY_BUDGET",
    "Containment",
    "ExactContainment",
    "FacetContainment",
    "SampledContainment",
    "cvxpy_compile_bytes",
    "make_containment",
    "memory_refusal",
]

#: Relative margin by which every certified row is tightened for the solver (limits scaled by
#: their size, containment by ``R``). Interior-point solvers meet their rows to about 1e-9
#: relative; the margin is a hundred times that, and costs about 1e-6 relative in the optimum.
CERTIFICATE_MARGIN = 1e-6


#: Most bytes the cvxpy compilation of one program may ask for (:func:`cvxpy_compile_bytes`):
#: a quarter of a common 16 GiB machine. Beyond it the program is refused with the numbers.
CVXPY_MEMORY_BUDGET = 4 * 2**30


def cvxpy_compile_bytes(problem: object, form: str, capacity: int) -> float:
    """An estimate of the memory, bytes, that cvxpy takes to compile the convex RG-OCP.

    1. The program is DPP: cvxpy keeps its constraint matrix as a tensor, one sparse column per
       (variable entry, Parameter entry) pair, so that a new Parameter value is a product.
    2. Where the program has a second-order cone (the exact form's rows, a ball control set),
       its conic solvers' ``format_constraints`` (cvxpy 1.9.4) reorder the cone's rows: they
       reshape that tensor into a sparse matrix of ``(n_var + 1)(n_param + 1)`` columns and
       convert it (CSR to CSC and back), each index array one 8-byte entry per column, three
       alive at the peak. So the compile takes at least ``24 (n_var + 1)(n_param + 1)`` bytes.
       Linear rows only (the facet and sampled forms with box controls) keep the tensor as it
       is: the estimate is then ``24 (n_var + n_param + 2)``, no product.
    3. Entries: the controls ``N m``, the states ``(N + 1) n``, ``R``, one cone epigraph per
       control (ball control set), the initial state ``n`` and nominal endpoint ``d``
       (Parameters); per containment row: the exact form's cone epigraph and target point
       (``d`` Parameters, plus the pad), the sampled form's ``M`` coefficients and vertex, the
       facet form's support value.

    Measured (HCW with ball controls, exact form, cvxpy 1.9.4 with Clarabel): at 2000
    points 337 MB traced by ``tracemalloc`` against 329 MB estimated, at 4000 a peak resident
    size of 1.30 GB against 1.23 GB; at 48,471 points one index array alone,
    ``8 (n_var + 1)(n_param + 1)``, is the 52.9 GiB allocation cvxpy failed. Rows the estimate
    leaves out (the limits' own epigraphs) only add to the truth: it is a lower estimate.
    """
    p = problem
    N, n, m, d = p.N, p.dynamics.n_state, p.dynamics.n_control, len(p.position_indices)
    variables = N * m + (N + 1) * n + 1 + (N if p.control_set == "ball" else 0)
    parameters = n + d
    if form == "exact":
        variables, parameters = variables + capacity, parameters + capacity * d + 1
    elif form == "sampled":
        variables += capacity * len(p.directions)
        parameters += capacity * d
    else:
        parameters += capacity
    if form != "exact" and p.control_set != "ball":
        return 24.0 * (variables + parameters + 2)
    return 24.0 * (variables + 1) * (parameters + 1)


def memory_refusal(problem: object, form: str, capacity: int, points: int) -> str:
    """Why the cvxpy program of ``capacity`` containment rows is refused, or "" when its
    :func:`cvxpy_compile_bytes` fits :data:`CVXPY_MEMORY_BUDGET`; ``points`` is what the rows
    stand for (the target's hull vertices, outer vertices or the facets)."""
    need = cvxpy_compile_bytes(problem, form, capacity)
    if need <= CVXPY_MEMORY_BUDGET:
        return ""
    return (
        f"containment = {form!r} with {points} target points would need about "
        f"{need / 2**30:.1f} GiB to compile in cvxpy (the index arrays of its parameter "
        "tensor grow with the variables times the Parameters, both with the points), over the "
        "budget of "
        f"{CVXPY_MEMORY_BUDGET / 2**30:.0f} GiB: use containment = 'facets' (one row per facet "
        f"of the sampled endpoints, {len(problem.directions)} directions, whatever the "
        "target), or fewer target samples"
    )


class Containment:
    """One form of ``Y ⊂ {x_nom(T) + R G s : |s| <= 1}``.

    Parameters
    ----------
    problem : RGOCP
    G : ndarray, shape (d, m)
        Endpoint map of the constant offsets.
    """

    #: Name of the form, as ``RGOCP.containment``.
    name: ClassVar[str]
    #: What the form calls one of :meth:`points`, in words.
    point_word: ClassVar[str] = "target point"
    #: Whether the witnesses must cover the target's pad around each of :meth:`points` too.
    pad_in_witness: ClassVar[bool] = True

    def __init__(self, problem: object, G: np.ndarray) -> None:
        self.problem = problem
        self.G = G
        self.pinv, self.pinv_norm = least_norm_map(G)

    def points(self, target: TargetSet) -> np.ndarray:
        """The points of ``target`` that the rows name, shape (V, d)."""
        return target.vertices

    def capacity_needed(self, target: TargetSet) -> int:
        """Rows needed for ``target`` (the program is rebuilt when it outgrows them)."""
        return len(self.points(target))

    def witnesses(self, target: TargetSet, final: np.ndarray, R: float) -> np.ndarray:
        """Least-norm offsets ``s_i`` reaching each of :meth:`points`, shape (V, m)."""
        if R <= 0:
            return np.zeros((len(self.points(target)), self.G.shape[1]))
        return (self.points(target) - final) @ self.pinv.T / R

    def check(self, target: TargetSet, final: np.ndarray, R: float) -> tuple[float, str]:
        """Worst violation of the exact containment (<= 0 holds), and what it is, in words."""
        if R <= 0:
            spread = np.abs(self.points(target) - final).max(initial=0.0) + target.pad
            return float(spread), "R_delta is 0 but the target is not the nominal endpoint"
        s = self.witnesses(target, final, R)
        pad = target.pad if self.pad_in_witness else 0.0
        norms = np.linalg.norm(s, axis=1) + pad * self.pinv_norm / R
        i = int(np.argmax(norms))
        return float(norms[i] - 1.0), f"{self.point_word} {i} needs |s| = {norms[i]:.9f}"

    def update(self, target: TargetSet) -> None:
        """Write ``target``'s :meth:`points` into the rows' Parameter (:meth:`cvxpy_rows`)."""
        self.vertices.value = _filled(self.points(target), self.vertices.shape[0])


class ExactContainment(Containment):
    """``|G^+ (p_i - x_N)| + eps |G^+|_2 <= (1 - tau) R`` per hull vertex (SOC rows)."""

    name = "exact"

    def cvxpy_rows(self, final: cp.Expression, R: cp.Expression, capacity: int) -> list:
        import cvxpy as cp

        d = self.G.shape[0]
        self.vertices = cp.Parameter((capacity, d), name="target_points")
        self.pad = cp.Parameter(nonneg=True, name="target_pad")
        offsets = self.vertices - np.ones((capacity, 1)) @ cp.reshape(final, (1, d), order="C")
        return [
            cp.norm(offsets @ self.pinv.T, 2, axis=1) + self.pinv_norm * self.pad
            <= (1.0 - CERTIFICATE_MARGIN) * R
        ]

    def update(self, target: TargetSet) -> None:
        super().update(target)
        self.pad.value = target.pad


class FacetContainment(Containment):
    """``h_Y(a_f) <= a_f.x_N + (1 - tau) R b_f`` per facet of ``hull{G s_j}``."""

    name = "facets"

    def __init__(self, problem: object, G: np.ndarray) -> None:
        super().__init__(problem, G)
        self.normals, self.offsets = endpoint_facets(G, problem.directions)

    def capacity_needed(self, target: TargetSet) -> int:
        return len(self.normals)

    def support_of(self, target: TargetSet) -> np.ndarray:
        """``h_Y(a_f)`` per facet, shape (F,), m; kept by the target's vertices and pad and the
        facets: a re-solve that moves only the start, its re-check, a program rebuilt, reuse it."""
        key = ("support", target.pad, target.dim, target.vertices.tobytes(), self.normals.tobytes())
        return memo(key, lambda: target.support(self.normals))

    def cvxpy_rows(self, final: cp.Expression, R: cp.Expression, capacity: int) -> list:
        import cvxpy as cp

        self.support = cp.Parameter(len(self.normals), name="target_support")
        return [
            self.support <= self.normals @ final + (1.0 - CERTIFICATE_MARGIN) * self.offsets * R
        ]

    def update(self, target: TargetSet) -> None:
        self.support.value = self.support_of(target)

    def check(self, target: TargetSet, final: np.ndarray, R: float) -> tuple[float, str]:
        gap = self.support_of(target) - self.normals @ final - R * self.offsets
        i = int(np.argmax(gap))
        return float(gap[i]), f"facet {i} of the sampled endpoints is short by {gap[i]:.3g} m"


class SampledContainment(Containment):
    """``v_i = x_N + sum_j mu_ij G s_j``, ``sum_j mu_ij = (1 - tau) R``, on outer vertices."""

    name = "sampled"
    point_word = "target vertex"

    def points(self, target: TargetSet) -> np.ndarray:
        return target.outer_vertices

    # The sampled rows put each vertex in R hull{G s_j}, inside the ellipsoid: the least-norm
    # witness of each vertex proves it (the pad is in the outer vertices).
    pad_in_witness = False

    def cvxpy_rows(self, final: cp.Expression, R: cp.Expression, capacity: int) -> list:
        import cvxpy as cp

        S = self.problem.directions
        self.vertices = cp.Parameter((capacity, self.G.shape[0]), name="target_vertices")
        self.mu = cp.Variable((capacity, len(S)), nonneg=True, name="mu")
        tight = (1.0 - CERTIFICATE_MARGIN) * R
        return combination_rows(final, tight, self.mu, S @ self.G.T, self.vertices)


def combination_rows(
    final: cp.Expression, total: cp.Expression, mu: cp.Variable, reach: np.ndarray, vertices
) -> list:
    """The paper's ``v_i = x_N + sum_j mu_ij G s_j``, ``sum_j mu_ij = total`` (``mu = R Lambda``)
    for the vertices ``v_i`` (V, d), ``reach = S G^T`` (M, d) the endpoint offset per direction."""
    import cvxpy as cp

    stacked = np.ones((vertices.shape[0], 1)) @ cp.reshape(final, (1, reach.shape[1]), order="C")
    return [cp.sum(mu, axis=1) == total, vertices == stacked + mu @ reach]


_FORMS = {form.name: form for form in (ExactContainment, FacetContainment, SampledContainment)}


def make_containment(problem: object, G: np.ndarray) -> Containment:
    """The containment form that ``problem.containment`` names, for the endpoint map ``G``."""
    return _FORMS[problem.containment](problem, G)


def _filled(points: np.ndarray, capacity: int) -> np.ndarray:
    """``points`` (V, d) padded to ``capacity`` rows with copies of the first (same rows)."""
    out = np.empty((capacity, points.shape[1]))
    out[: len(points)] = points
    out[len(points) :] = points[0]
    return out
