"""Per-direction certified pads of the lifted set (rgocp.reach.facet_pad).

Against realisations propagated by scipy's solve_ivp (tests/reference.py, nothing of rgocp),
half of their orientations on the ball's boundary sphere: at every output time each
direction's pad bounds its measured support miss, so every realisation lies in the polytope;
pads a quarter as large are caught; without the per-sample data the pad is the sphere bound
or the uniform pad.
"""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from reference import grasp_realisations
from scipy.spatial import ConvexHull

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import facet_pad
from rgocp.reach.facet_pad import (
    chosen_target_set,
    direction_pad_set,
    direction_pads,
    directional_sample_miss,
)
from rgocp.reach.lifted import lifted_tube
from rgocp.reach.thinning import thin_tube
from rgocp.verify import _direction_pad_check

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
CENTER = np.array([5.5, 0.0, 0.0])
RATE = np.array([0.0, 0.0698, 0.0])  # the paper's, world frame
RHO = 0.17

#: Realisations' integration error (solve_ivp at rtol 1e-12 over 30 s): far below it.
_ROUNDING = 1e-9


def _beyond(points, directions, offsets):
    """How far the points (n, 3) reach beyond the planes ``a.x <= offset`` at most, m."""
    return float(np.max((points @ directions.T).max(axis=0) - offsets))


@pytest.fixture(scope="module")
def paper_few():
    """The paper's target with 60 boundary samples (the boundary case of boundary_curvature,
    below which the refined cover sets the uniform pad, so that a scenario keeps the hull)
    and 1e4 independent realisations at its times."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, center=CENTER, samples=60)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 10_000, 3, times)
    return tube, truth


@pytest.mark.slow
def test_every_direction_pad_bounds_its_miss_at_every_time(paper_few):
    tube, truth = paper_few
    assert tube.boundary_curvature is not None  # the per-sample route is the one tested
    gains = []
    for i in range(len(tube.times)):
        out = direction_pad_set(tube, i)
        assert out is not None
        polytope, directions, pads = out
        support = (tube.points[:, i] @ directions.T).max(axis=0)
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
        assert _beyond(truth[:, i], directions, support + pads) <= _ROUNDING
        # The polytope's vertices are those planes' intersection: the same set.
        assert _beyond(polytope.vertices, directions, support + pads) <= 1e-9
        assert np.all(pads <= tube.pad[i] + 1e-15)  # never above the uniform pad
        # A quarter of the pads is caught where the truth leaves the hull at all.
        if np.max(miss) > 1e-6:
            assert _beyond(truth[:, i], directions, support + pads / 4) > 0
        gains.append(float(np.median(pads) / tube.pad[i]))
    # Not all directions pay the worst one's pad (measured: median about 0.75 at 30 s).
    assert min(gains) < 0.9


#: The centre's uncertainty of the Gronwall tube, m: every true grasp point is one of the
#: rigid motion's plus a centre displacement of at most this.
CENTER_RADIUS = 0.01


@pytest.fixture(scope="module")
def gronwall_tube():
    """The paper's target on Gronwall's boundary case (no per-sample data), three times, its
    centre known to :data:`CENTER_RADIUS`."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.array([0.0, 15.0, 30.0])
    return lifted_tube(
        body, ball, times, GRASP, center=CENTER, samples=60, orientation_term="gronwall",
        center_radius=CENTER_RADIUS,
    )  # fmt: skip


def test_without_per_sample_data_the_pad_is_the_sphere_or_the_uniform_pad(gronwall_tube):
    tube = gronwall_tube
    assert tube.boundary_curvature is None
    directions = np.eye(3)
    support = (tube.points[:, -1] @ directions.T).max(axis=0)
    sphere = directions @ CENTER + 1.0 + CENTER_RADIUS - support
    np.testing.assert_allclose(
        direction_pads(tube, directions, -1), np.minimum(sphere, tube.pad[-1]), rtol=0, atol=0
    )
    # The sphere bound against the truth: solve_ivp motions, each moved by the centre's
    # radius along the direction (the worst displacement). Towards a sample's own image the
    # hull reaches the grasp sphere, so the bound is the centre's radius alone and the truth
    # comes within the realisations' spacing of it: a pad without the centre's term (or with
    # it subtracted) is caught by about that radius (mut34: facet_pad's sphere bound).
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 2000, 7, tube.times)
    for i in range(len(tube.times)):
        toward = tube.points[:, i] - tube.center[i]
        toward /= np.linalg.norm(toward, axis=1, keepdims=True)
        pads = direction_pads(tube, toward, i)
        support = (tube.points[:, i] @ toward.T).max(axis=0)
        miss = (truth[:, i] @ toward.T).max(axis=0) + CENTER_RADIUS - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
        assert np.max(miss - (pads - CENTER_RADIUS / 2)) > 0, i  # half the term is caught
    # A scenario keeps the hull with its uniform pad there.
    chosen = chosen_target_set(tube)
    assert chosen.pad == tube.pad[-1]
    np.testing.assert_array_equal(chosen.vertices, tube.target_set(-1).vertices)


@pytest.mark.slow
def test_a_scenario_with_few_samples_keeps_the_refined_hull_and_the_polytope_holds(paper_few):
    tube, truth = paper_few
    chosen = chosen_target_set(tube)
    polytope, _, _ = direction_pad_set(tube, -1)
    # The refined cover, tried wherever the body-rate grid is, sets the uniform pad here below
    # every per-sample term the directions use: the scenario keeps the hull with that pad.
    assert tube.refined_pad is not None and tube.refined_pad[-1] < tube.pad_second[-1]
    assert chosen.pad == tube.pad[-1]
    np.testing.assert_array_equal(chosen.vertices, tube.target_set(-1).vertices)
    hull = ConvexHull(chosen.vertices).equations  # inside hull (+) ball needs these rows
    assert float(np.max(truth[:, -1] @ hull[:, :3].T + hull[:, 3])) <= chosen.pad + _ROUNDING
    # The per-direction polytope, certified too (what a report and `rgocp verify` read: the
    # rows' pads against the realisations' misses, which fails once the pads are a quarter).
    assert polytope.pad == 0.0
    planes = ConvexHull(polytope.vertices).equations  # the polytope's own facets
    assert float(np.max(truth[:, -1] @ planes[:, :3].T + planes[:, 3])) <= _ROUNDING
    assert "per-direction polytope" in polytope.summary()
    assert polytope.certificate()["largest_pad_m"] <= tube.pad_second[-1]
    check = _direction_pad_check(polytope, truth[:, -1])
    assert check.ok and check.value <= 0.0
    polytope.direction_pads = polytope.direction_pads / 4
    assert not _direction_pad_check(polytope, truth[:, -1]).ok


@pytest.fixture(scope="module")
def paper_two_times():
    """The paper's target with 60 boundary samples at 0 and 30 s (per-sample data, 0.3 s)."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    return lifted_tube(body, ball, np.array([0.0, 30.0]), GRASP, center=CENTER, samples=60)


def _assert_sphere_or_uniform_pads(tube, seed: int) -> None:
    """Every direction's pad of ``tube``, at every time, is the sphere bound or the tube's
    uniform pad, and holds 2000 solve_ivp realisations (drawn with ``seed``)."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 2000, seed, tube.times)
    for i in range(len(tube.times)):
        _, directions, pads = direction_pad_set(tube, i)
        support = (tube.points[:, i] @ directions.T).max(axis=0)
        sphere = directions @ CENTER + 1.0 - support
        np.testing.assert_array_equal(pads, np.maximum(np.minimum(sphere, tube.pad[i]), 0.0))
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))


def test_a_thinned_tube_takes_the_sphere_or_the_uniform_pad(paper_two_times):
    """A thinned tube keeps its per-sample boundary data, but its points are no longer the
    samples the data belong to: step 3 does not apply (the module docstring, "Where it
    fails"), and every direction's pad is the sphere bound or the thinned uniform pad, which
    hold independent realisations (mut34: with the thinned tube let into step 3 the samples'
    misses were paired with other points)."""
    thin = thin_tube(paper_two_times, 66)
    assert thin.boundary_curvature is not None and thin.vertex_excess is not None  # the case
    _assert_sphere_or_uniform_pads(thin, seed=9)


def test_at_a_first_order_time_the_pads_are_the_sphere_or_the_uniform_pad(paper_two_times):
    """Step 4: where the tube's orientation pad is the first-order one, no direction's pad
    goes below ``min(m_S(a), eps)``. No tube of the tests has such a time with per-sample data
    (the refined cover marks its times second order), so the 60-sample tube is relabelled: its
    certified orientation part as ``pad_first``, ``pad_second`` twice it, ``pad`` unchanged
    (still certified). Its pads must be the sphere bound or the uniform pad and hold
    independent realisations (mut35: with step 3 let in at first-order times, ``pad -
    pad_second`` took the orientation part off the rest)."""
    tube = paper_two_times
    assert tube.boundary_curvature is not None  # the case
    # The refined cover (tried wherever the body-rate grid is) lowers ``pad`` below the
    # per-sample route's here; the relabelled tube drops its mark and keeps ``pad``.
    relabelled = dataclasses.replace(
        tube,
        pad_order=("first",) * len(tube.times),
        pad_first=tube.pad_second.copy(),
        pad_second=2 * tube.pad_second,
        refined_pad=None,
    )
    _assert_sphere_or_uniform_pads(relabelled, seed=13)


def test_each_pairs_own_miss_is_its_own_whatever_pairs_come_with_it(paper_two_times):
    """Step 3's ``b_k(a)`` of a (sample, direction) pair depends on that pair alone: computed
    with the pairs in reverse order, or beyond one chunk, each pair's value is the same, finite
    and non-negative (mut34: a chunk loop from 1 left the first pair's value uninitialised)."""
    curvature = paper_two_times.boundary_curvature
    rng = np.random.default_rng(4)
    n = facet_pad._CHUNK + 5  # two chunks
    samples = rng.integers(0, len(curvature.cell_arcs), n)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    forward = directional_sample_miss(curvature, samples, directions, 1)
    backward = directional_sample_miss(curvature, samples[::-1], directions[::-1], 1)
    assert np.all(np.isfinite(forward)) and np.all(forward >= 0)
    np.testing.assert_array_equal(forward, backward[::-1])


def test_bad_time_index_names_the_argument(gronwall_tube):
    with pytest.raises(InvalidInputError, match="index"):
        direction_pad_set(gronwall_tube, 99)
    with pytest.raises(InvalidInputError, match="sphere_directions"):
        direction_pad_set(gronwall_tube, -1, 2)


def test_the_inertia_grids_union_keeps_no_members_boundary_case(monkeypatch):
    """Where the inertia box refuses, the tube is the union of a grid of inertias' tubes with
    the worst member's fields: its per-sample boundary case is not the union's (rt-tube33:
    facet_pad paired it with the last member's boundary points, 16 mm apart), so the union
    carries none and a scenario gets the hull with its uniform pad."""
    from rgocp.reach import lifted

    members, own = [], lifted.lifted_tube

    def refusing_box(*args, **kwargs):
        if kwargs.get("_inertia_cell") is not None:
            raise InvalidInputError("the box refused (forced)")
        members.append(own(*args, **kwargs))
        return members[-1]

    monkeypatch.setattr(lifted, "lifted_tube", refusing_box)
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    union = own(
        body, ball, np.arange(0.0, 31.0, 10.0), GRASP, samples=20, inertia_tolerance=0.05,
        inertia_grid=2,
    )  # fmt: skip
    assert union.inertia_grid == len(members) > 1
    assert all(m.boundary_curvature is not None for m in members)  # the case that mattered
    assert union.boundary_curvature is None
    assert chosen_target_set(union).pad == union.pad[-1]


def test_on_the_refined_cover_the_pads_hold_and_a_scenario_keeps_the_hull():
    """With 20 boundary samples the refined cover (rgocp.reach.refined_cover) sets the uniform
    pad, below ``pad_second``: the directions' pads must take the rest of the pad beyond the
    refined orientation pad (from ``pad_second`` they were 3.8 mm under the truth at 0 s), and
    a scenario keeps the hull, which the polytope no longer beats."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.array([0.0, 15.0, 30.0])
    tube = lifted_tube(body, ball, times, GRASP, center=CENTER, samples=20)
    assert tube.refined_pad is not None and np.all(tube.refined_pad < tube.pad_second)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 4000, 5, times)
    for i in range(len(times)):
        _, directions, pads = direction_pad_set(tube, i)
        support = (tube.points[:, i] @ directions.T).max(axis=0)
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
    chosen = chosen_target_set(tube)
    assert chosen.pad == tube.pad[-1]


# --- Step 3 per pair against exact quadratic models (mut35) -------------------------------

_FORM_KEYS = ("11", "22", "12", "1x", "2x", "xx", "d1", "d2", "dx")


def _bilinear(S, u, v):
    """``S[u, v]`` for a symmetric vector-valued form ``S`` (3, 3, 3), vectors (..., 3)."""
    return np.einsum("...il,...l->...i", np.tensordot(u, S, axes=(-1, 1)), v)


def _quadratic_model(rng, kind, rho):
    """A unit point ``x`` of the sphere, a tangent frame and a model ``f_2(y) = Df w + S[w, w]
    / 2`` (``w = y - rho x``): random, or shapes where one term of step 3a's ``L_s`` or of
    step 8a's coefficients decides (``"gradient"``: no ``S``, ``Df x`` against ``Df e_1``;
    ``"mixed"``: ``S[x, u]`` only, of rank one; ``"turn"``: ``S[u, u] = -S[x, x]``; the
    saddles ``S[e_1, e_1] = -S[e_2, e_2]``; ``"radial"`` and ``"cancelling"`` below)."""
    x = rng.normal(size=3)
    x /= np.linalg.norm(x)
    e1 = np.cross(x, rng.normal(size=3))
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(x, e1)
    Df = rng.normal(size=(3, 3))
    S = rng.normal(size=(3, 3, 3))
    S = S + S.transpose(0, 2, 1)
    if kind == "gradient":
        S = np.zeros((3, 3, 3))
        Df = np.outer(rng.normal(size=3), e1) + np.outer(rng.normal(size=3), e2)
        Df -= np.outer(3 * Df @ e1, x)
    elif kind == "mixed":
        Df = np.zeros((3, 3))
        # rank one, so B_k = C_k (the Frobenius-type B_k of the test is then attained)
        tangent = np.outer(rng.normal(size=3), np.cos(1.0) * e1 + np.sin(1.0) * e2)
        S = np.einsum("j,il->ijl", x, tangent) + np.einsum("ij,l->ijl", tangent, x)
    elif kind == "turn":
        Df = np.zeros((3, 3))
        shape = np.outer(e1, e1) + np.outer(e2, e2) - np.outer(x, x)
        S = 2 * rng.normal(size=3)[:, None, None] * shape
    elif kind == "radial":  # S[x, x] only: step 8a's sin^2 a + cos a - cos^2 a alone
        Df = np.zeros((3, 3))
        S = rng.normal(size=3)[:, None, None] * np.outer(x, x)
    elif kind == "cancelling":  # Df e_1 = -5 rho S[e_1, x]: the first harmonic's two parts
        m = rng.normal(size=3)  # cancel but for 2 a m (a = s / rho), as 8a derives
        S = np.einsum("i,j,l->ijl", m, e1, x) + np.einsum("i,j,l->ijl", m, x, e1)
        Df = -5 * rho * np.outer(m, e1)
    elif kind in ("saddle", "saddle and gradient"):
        saddle = np.outer(e1, e1) - np.outer(e2, e2)
        S = rng.normal(size=3)[:, None, None] * saddle
        Df = 8 * np.outer(rng.normal(size=3), e1) if kind != "saddle" else np.zeros((3, 3))
    return x, e1, e2, Df, S


def _model_curvature(models, arcs, rho):
    """What ``directional_sample_miss`` reads of a BoundaryCurvature, from exact models (one
    time): the forms on each frame, the norms of step 8c (``B_k`` the Frobenius-type bound
    ``sqrt(sum_i |S_i|^2)`` of the bilinear norm) and no remainder or slack."""
    count = len(models)
    forms = {key: np.zeros((count, 1, 3)) for key in _FORM_KEYS}
    norms = {key: np.zeros((count, 1)) for key in ("df_radial", "df_tangent", "bilinear", "mixed")}
    for n, (x, e1, e2, Df, S) in enumerate(models):
        unit = {"1": e1, "2": e2, "x": x}
        for key in _FORM_KEYS:
            first, second = unit.get(key[0]), unit[key[1]]
            forms[key][n, 0] = Df @ second if key[0] == "d" else _bilinear(S, first, second)
        frame = np.stack([e1, e2], axis=1)
        norms["df_radial"][n, 0] = np.linalg.norm(Df @ x)
        norms["df_tangent"][n, 0] = np.linalg.norm(Df @ frame, 2)
        norms["bilinear"][n, 0] = np.sqrt(sum(np.linalg.norm(S_i, 2) ** 2 for S_i in S))
        norms["mixed"][n, 0] = np.linalg.norm(_bilinear(S, x, frame.T).T, 2)
    return SimpleNamespace(
        arc_terms=SimpleNamespace(rho=rho, **norms),
        cell_arcs=np.asarray(arcs, float),
        forms=forms,
        model_slack=np.zeros((count, 1)),
        model_rest=np.zeros((count, 1)),
    )


def _dense_model_curvature(model, arc, rho, phases=256, parts=256):
    """``g_2''(s; theta)`` on a dense grid of phases and arcs in ``[0, arc]``, (phases, parts
    + 1, 3), ``g_2'' = d^2/ds^2 f_2(gamma(s))`` by the chain rule (``Df gamma'' + S[gamma',
    gamma'] + S[w, gamma'']``), not step 8a's expansion; and the arcs."""
    x, e1, e2, Df, S = model
    theta = 2 * np.pi * np.arange(phases) / phases
    s = np.linspace(0.0, arc, parts + 1)
    u = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2  # (phases, 3)
    cos, sin = np.cos(s / rho)[None, :, None], np.sin(s / rho)[None, :, None]
    gamma = rho * (cos * x + sin * u[:, None])
    velocity = cos * u[:, None] - sin * x
    acceleration = -gamma / rho**2
    g2 = acceleration @ Df.T + _bilinear(S, velocity, velocity)
    return g2 + _bilinear(S, gamma - rho * x, acceleration), s


def test_each_pairs_own_miss_bounds_its_models_dense_maximum():
    """Step 3 per pair, where the tubes' tests cannot see it (the sample's uniform miss caps
    ``b_k(a)`` there): on exact quadratic models (remainder and slack zero, so ``b_k(a)`` is
    step 3a-b's bound of the model's integral alone; 18 models, 54 pairs, arcs of 0.3 and
    1.2 rad over rho) ``b_k(a)`` bounds the model's own ``max_theta int s max(0, -a.g_2'')
    ds`` on 256 phases and 256 parts of the arc, and their sums are within a factor 2
    (measured 1.36); and step 3a's Lipschitz term, read off as the change of ``b_k(a)`` when
    the four norms are zero, divided by ``step / 2 ell^2 / 2``, bounds the dense ``max |d
    g_2'' / ds|`` (mut35: step 3's phases, harmonics, coefficients and ``L_s`` survived every
    tube test)."""
    rho = RHO
    rng = np.random.default_rng(11)
    kinds = ("random", "random", "gradient", "mixed", "turn", "saddle", "saddle and gradient")
    kinds += ("radial", "cancelling")
    models = [_quadratic_model(rng, kind, rho) for kind in kinds for _ in range(2)]
    arcs = rho * np.tile([0.3, 1.2], len(kinds))  # a_max = arc / rho from 0.3 to 1.2
    curvature = _model_curvature(models, arcs, rho)
    samples = np.repeat(np.arange(len(models)), 3)
    directions = rng.normal(size=(len(samples), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    own = directional_sample_miss(curvature, samples, directions, 0)
    bare = SimpleNamespace(**vars(curvature))
    bare.arc_terms = SimpleNamespace(
        rho=rho, **{key: 0.0 * value for key, value in vars(curvature.arc_terms).items()
                    if key != "rho"}
    )  # fmt: skip
    lipschitz_free = directional_sample_miss(bare, samples, directions, 0)
    miss, slope, scale = (np.zeros(len(samples)) for _ in range(3))
    for k, model in enumerate(models):
        g2, s = _dense_model_curvature(model, arcs[k], rho)
        pairs = np.flatnonzero(samples == k)
        integrand = s[:, None] * np.maximum(0.0, -(g2 @ directions[pairs].T))
        integral = (integrand[:, 1:] + integrand[:, :-1]).sum(axis=1) * (s[1] - s[0]) / 2
        miss[pairs] = integral.max(axis=0)  # over the phases
        slope[pairs] = np.max(np.linalg.norm(np.diff(g2, axis=1), axis=-1)) / (s[1] - s[0])
        scale[pairs] = np.max(np.linalg.norm(g2, axis=-1))
    assert np.all(own >= miss), float(np.min(own - miss))
    assert own.sum() < 2.0 * miss.sum()  # the smallest ratio 1.011
    ell = arcs[samples]
    lip = (own - lipschitz_free) / (ell / facet_pad.DIRECTION_PARTS / 2 * ell**2 / 2)
    assert np.all(lip >= slope), float(np.min(lip / slope))
    # Step 3c: the computed g_2'' is trusted to the slack. Each true model here is the one
    # computed with Df x moved by rho slack v (|g_2'' - computed| = slack |cos a| <= slack),
    # v the pair's direction, so the truth's integral grows by nearly slack ell^2 / 2.
    slack = 0.5 * scale  # half the model's largest |g_2''|
    trusted = SimpleNamespace(**vars(curvature))
    trusted.model_slack = np.zeros((len(models), 1))
    firsts = np.flatnonzero(np.diff(samples, prepend=-1))  # one pair per sample
    trusted.model_slack[samples[firsts], 0] = slack[firsts]
    with_slack = directional_sample_miss(trusted, samples[firsts], directions[firsts], 0)
    for n, pair in enumerate(firsts):
        x, e1, e2, Df, S = models[samples[pair]]
        moved = Df + rho * slack[pair] * np.outer(directions[pair], x)
        g2, s = _dense_model_curvature((x, e1, e2, moved, S), arcs[samples[pair]], rho)
        integrand = s * np.maximum(0.0, -(g2 @ directions[pair]))
        true = np.max((integrand[:, 1:] + integrand[:, :-1]).sum(axis=1)) * (s[1] - s[0]) / 2
        assert with_slack[n] >= true, (n, with_slack[n] - true)


def test_step_8s_model_integral_bounds_its_models_dense_maximum():
    """rgocp.reach.boundary_curvature's step 8 (``model_curvature``, the uniform-in-direction
    counterpart of step 3 here) on the same exact models: it bounds ``max_theta int s
    |g_2''(s; theta)| ds`` on the dense grid and is within a factor 2 of it in sum (measured
    1.39, the smallest ratio 1.057), and its
    ``L_s`` term (the change with the four norms zero) bounds the dense ``max |d g_2'' / ds|``
    (mut35: step 8's ``L_s``, phases and coefficients survived the tubes' tests)."""
    from rgocp.reach.boundary_curvature import _MODEL_PARTS, model_curvature

    rho = RHO
    rng = np.random.default_rng(12)
    kinds = ("random", "random", "gradient", "mixed", "turn", "saddle", "saddle and gradient")
    kinds += ("radial", "cancelling")
    models = [_quadratic_model(rng, kind, rho) for kind in kinds for _ in range(2)]
    arcs = rho * np.tile([0.3, 1.2], len(kinds))
    curvature = _model_curvature(models, arcs, rho)
    zero = np.zeros((len(models), 1))
    own = model_curvature(curvature.forms, curvature.arc_terms, arcs, zero)[:, 0]
    bare = SimpleNamespace(
        rho=rho, **{key: 0.0 * value for key, value in vars(curvature.arc_terms).items()
                    if key != "rho"}
    )  # fmt: skip
    free = model_curvature(curvature.forms, bare, arcs, zero)[:, 0]
    miss, slope = np.zeros(len(models)), np.zeros(len(models))
    for k, model in enumerate(models):
        g2, s = _dense_model_curvature(model, arcs[k], rho)
        integrand = s * np.linalg.norm(g2, axis=-1)
        miss[k] = np.max((integrand[:, 1:] + integrand[:, :-1]).sum(axis=1)) * (s[1] - s[0]) / 2
        slope[k] = np.max(np.linalg.norm(np.diff(g2, axis=1), axis=-1)) / (s[1] - s[0])
    assert np.all(own >= miss), float(np.min(own - miss))
    assert own.sum() < 2.0 * miss.sum()
    lip = (own - free) / (arcs / _MODEL_PARTS / 2 * arcs**2 / 2)
    assert np.all(lip >= slope), float(np.min(lip / slope))


def _phase_model(kind, theta, rho, direction, turn=3.0):
    """An exact quadratic model whose ``|g_2''(s; .)|`` has its largest value at the phase
    ``theta`` at every arc and whose weighted sum over the arc is as curved there as step 8d
    allows (so its phase allowance is tight), all of ``g_2''`` along ``direction``:
    ``"first"``: ``Df x = 4 m``, ``Df u(theta) = m`` (``|g_2''| rho = 4 cos a + sin a cos(. -
    theta)``); ``"second"``: ``S = m (3 I_T + second harmonic of phase 2 theta)``
    (``|g_2''| = |cos 2a| (3 + cos(2 (. - theta)))``); ``"radial"`` with ``theta`` its sign:
    ``S = m (I_T + 0.6 sign(theta) x x^T)``, no phase dependence (step 8a's ``S[x, x]`` term
    against the turn's, both signs)."""
    x, e1, e2 = np.eye(3)
    m = np.asarray(direction, float)
    Df, S = np.zeros((3, 3)), np.zeros((3, 3, 3))
    if kind == "first":
        Df = np.outer(m, 4.0 * x + np.cos(theta) * e1 + np.sin(theta) * e2)
    elif kind == "second":
        harmonic = np.cos(2 * theta) * (np.outer(e1, e1) - np.outer(e2, e2))
        harmonic += np.sin(2 * theta) * (np.outer(e1, e2) + np.outer(e2, e1))
        S = np.einsum("i,jl->ijl", m, turn * (np.outer(e1, e1) + np.outer(e2, e2)) + harmonic)
    else:
        shape = np.outer(e1, e1) + np.outer(e2, e2) + 0.6 * np.sign(theta) * np.outer(x, x)
        S = np.einsum("i,jl->ijl", m, shape)
    return x, e1, e2, Df, S


def test_step_8ds_phase_allowance_and_slack_bound_the_dense_weighted_sum():
    """Step 8d alone (``model_curvature`` with the four norms zero: ``L_s`` is zero and it
    returns the grid's largest weighted sum ``F(theta) = sum_j w_j |g_2''(s_j; theta)|`` plus
    the phase allowance). On models whose ``F`` peaks on the grid, between its phases and a
    quarter of the way (every ``pi / (2 m)``), as curved there as the second-order allowance
    pays for (the true shortfall up to 0.9992 of it), and on models where ``g_2''`` vanishes
    on the circle, it bounds ``max F`` on 512 phases (the peaks among them), ``F`` from the
    chain rule and from the weights ``int s ds`` of each part split between its ends, not
    from step 8a's expansion or 8c's weights; with ``slack`` it bounds the ``F`` of the model
    moved by ``slack`` in ``g_2''``. Arcs of ``0.3``, ``pi / 4`` (the second harmonic
    vanishes at the last end) and ``1.2`` rad over rho. (mut36: step 8d's phases, harmonic
    norms, accumulations and factors, 8a's ``S[x, x]`` coefficient and the slack's sign
    survived every other test, hidden by ``L_s``'s first-order term.)"""
    from rgocp.reach.boundary_curvature import _MODEL_PARTS, _MODEL_PHASES, model_curvature

    rho, phases = RHO, 512
    rng = np.random.default_rng(13)
    unit = np.pi / _MODEL_PHASES  # half the grid's spacing
    halves, odd = unit * 0.5 * np.arange(4 * _MODEL_PHASES), unit * np.arange(1, 64, 2)
    models, arcs = [], []
    # (kind, arc over rho, peaks): every half unit on one arc (the first harmonic's period is
    # 2 pi, the second's pi), the grid's midpoints (odd units) on the others
    for kind, arc, thetas, turn in (
        ("first", 0.3, halves, 0), ("first", 1.2, odd, 0), ("second", 0.3, halves[:64], 3.0),
        ("second", np.pi / 4, odd[:16], 3.0), ("second", 1.2, odd[:16], 3.0),
        ("second", 0.3, odd[:16], 0.5), ("radial", 0.3, [-1.0, 1.0], 0),
        ("radial", np.pi / 4, [-1.0, 1.0], 0), ("radial", 1.2, [-1.0, 1.0], 0),
    ):  # fmt: skip
        for theta in thetas:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            models.append(_phase_model(kind, theta, rho, direction, turn))
            arcs.append(arc * rho)
    arcs = np.array(arcs)
    curvature = _model_curvature(models, arcs, rho)
    bare = SimpleNamespace(
        rho=rho, **{key: 0.0 * value for key, value in vars(curvature.arc_terms).items()
                    if key != "rho"}
    )  # fmt: skip
    slack = np.zeros((len(models), 1))
    own = model_curvature(curvature.forms, bare, arcs, slack)[:, 0]
    trusted = 0.3 + np.zeros((len(models), 1))
    with_slack = model_curvature(curvature.forms, bare, arcs, trusted)[:, 0]
    largest, moved_largest = np.zeros(len(models)), np.zeros(len(models))
    for k, (x, e1, e2, Df, S) in enumerate(models):
        g2, s = _dense_model_curvature(models[k], arcs[k], rho, phases, _MODEL_PARTS)
        ints = np.diff(s**2) / 2  # int s ds over each part, half to each of its ends
        weights = np.append(ints, 0.0) / 2 + np.insert(ints, 0, 0.0) / 2
        sums = np.linalg.norm(g2, axis=-1) @ weights
        largest[k] = np.max(sums)
        # The truth: Df x moved by -rho slack v, so g_2'' by cos(a) slack v, v along g_2''
        # at s = 0 at the largest phase (its size there grows by the whole slack).
        v = g2[np.argmax(sums), 0] / np.linalg.norm(g2[np.argmax(sums), 0])
        moved = Df - rho * trusted[k, 0] * np.outer(v, x)
        g2, _ = _dense_model_curvature((x, e1, e2, moved, S), arcs[k], rho, phases, _MODEL_PARTS)
        moved_largest[k] = np.max(np.linalg.norm(g2, axis=-1) @ weights)
    rounding = 1e-12 * largest  # the code's and this test's rounding, far below every term
    assert np.all(own >= largest - rounding), float(np.min(own - largest))
    assert np.all(with_slack >= moved_largest - rounding), float(np.min(with_slack - moved_largest))
