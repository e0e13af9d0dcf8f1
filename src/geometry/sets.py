"""Convex sets in R^n: balls, ellipsoids, polytopes and their Minkowski sums with a ball.

Every set offers its support function ``h(d) = max_{x in S} d.x`` (for any direction, unit or
not), the Euclidean distance from a point to the set, and membership. The two are exact, not
sampled: the RG-OCP's guarantees are only as good as these enclosures.

Padding by ``eps`` (the paper's ``S ⊕ B(0, eps)``, eq. paddedEllipsoid) is exact on both sides:

.. math:: h_{S \\oplus B(0, \\varepsilon)}(d) = h_S(d) + \\varepsilon |d|, \\qquad
          \\operatorname{dist}(x, S \\oplus B(0, \\varepsilon))
          = \\max(\\operatorname{dist}(x, S) - \\varepsilon, 0).

Membership ``contains(points, atol)`` means "at Euclidean distance at most ``atol`` from the
set"; with the default ``atol=0`` it is the exact test of the set's definition, so a point computed
to lie on the boundary may come out either way by rounding.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
from scipy.optimize import linprog, nnls
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

from ..checks import as_finite_array, as_positive_float
from ..errors import InvalidInputError

__all__ = ["Ball", "ConvexSet", "Ellipsoid", "PaddedSet", "Polytope"]

#: Relative tolerance (to the set's size) under which two facets, or two vertices, of a polytope
#: are taken to coincide.
_MERGE_TOLERANCE = 1e-10

#: Newton iterations allowed for the ellipsoid's secular equation; convergence is monotone and
#: takes about ten from the starting point used, so this is only a guard.
_MAX_NEWTON_STEPS = 200


class ConvexSet(ABC):
    """A compact convex set in R^n, given by its support function and its distance function.

    Subclasses implement :meth:`support` and :meth:`distance`; :meth:`contains` and
    :meth:`padded` follow from them.
    """

    #: Dimension n of the ambient space.
    dim: int

    @abstractmethod
    def support(self, directions: object) -> np.ndarray:
        """Support function ``h(d) = max_{x in S} d.x``.

        Parameters
        ----------
        directions : array_like, shape (..., n)
            Directions; they need not be unit vectors (``h`` is positively homogeneous).

        Returns
        -------
        numpy.ndarray, shape (...)
        """

    @abstractmethod
    def distance(self, points: object) -> np.ndarray:
        """Euclidean distance from each point to the set, zero inside.

        Parameters
        ----------
        points : array_like, shape (..., n)

        Returns
        -------
        numpy.ndarray, shape (...)
        """

    def contains(self, points: object, atol: float = 0.0) -> np.ndarray:
        """Whether each point lies within Euclidean distance ``atol`` of the set.

        Parameters
        ----------
        points : array_like, shape (..., n)
        atol : float, optional
            Distance tolerance, in the units of the points; ``0`` tests membership itself.

        Returns
        -------
        numpy.ndarray of bool, shape (...)
        """
        atol = as_positive_float(atol, "atol", allow_zero=True)
        return self.distance(points) <= atol

    def padded(self, eps: float) -> ConvexSet:
        """The Minkowski sum ``S ⊕ B(0, eps)``, exact in support and in membership.

        Parameters
        ----------
        eps : float
            Pad radius, >= 0, in the units of the points.
        """
        return PaddedSet(self, eps)

    def _check_directions(self, directions: object) -> np.ndarray:
        return as_finite_array(directions, "directions", (self.dim,), batched=True)

    def _check_points(self, points: object) -> np.ndarray:
        return as_finite_array(points, "points", (self.dim,), batched=True)


class PaddedSet(ConvexSet):
    """The Minkowski sum ``base ⊕ B(0, pad)`` of a convex set and a closed ball at the origin.

    Parameters
    ----------
    base : ConvexSet
        The set being padded.
    pad : float
        Radius of the ball, >= 0.
    """

    def __init__(self, base: ConvexSet, pad: float) -> None:
        if not isinstance(base, ConvexSet):
            raise InvalidInputError(
                f"Expected `base` to be a ConvexSet, got {type(base).__name__}."
            )
        pad = as_positive_float(pad, "eps", allow_zero=True)
        # Pads add up, so a padded padded set keeps a single level of indirection.
        if isinstance(base, PaddedSet):
            pad += base.pad
            base = base.base
        self.base = base
        self.pad = pad
        self.dim = base.dim

    def support(self, directions: object) -> np.ndarray:
        d = self._check_directions(directions)
        return self.base.support(d) + self.pad * np.linalg.norm(d, axis=-1)

    def distance(self, points: object) -> np.ndarray:
        return np.maximum(self.base.distance(self._check_points(points)) - self.pad, 0.0)

    def padded(self, eps: float) -> PaddedSet:
        return PaddedSet(self, eps)

    def __repr__(self) -> str:
        return f"PaddedSet({self.base!r}, pad={self.pad!r})"


class Ball(ConvexSet):
    """The closed Euclidean ball ``{x : |x - center| <= radius}``.

    Parameters
    ----------
    center : array_like, shape (n,)
    radius : float
        Radius, >= 0 (zero gives a point).
    """

    def __init__(self, center: object, radius: float) -> None:
        self.center = as_finite_array(center, "center", (None,))
        self.radius = as_positive_float(radius, "radius", allow_zero=True)
        self.dim = self.center.shape[0]

    def support(self, directions: object) -> np.ndarray:
        d = self._check_directions(directions)
        return d @ self.center + self.radius * np.linalg.norm(d, axis=-1)

    def distance(self, points: object) -> np.ndarray:
        x = self._check_points(points)
        return np.maximum(np.linalg.norm(x - self.center, axis=-1) - self.radius, 0.0)

    def padded(self, eps: float) -> Ball:
        """The ball of the same centre and radius ``radius + eps``: exactly ``S ⊕ B(0, eps)``."""
        return Ball(self.center, self.radius + as_positive_float(eps, "eps", allow_zero=True))

    def __repr__(self) -> str:
        return f"Ball(center={self.center.tolist()}, radius={self.radius!r})"


class Ellipsoid(ConvexSet):
    """The ellipsoid ``{x : (x - c)^T Q^{-1} (x - c) <= 1}``, degenerate ones included.

    ``Q`` is symmetric positive semidefinite; where it is singular the set is flat (the image of the
    unit ball under ``Q^{1/2}``), e.g. a segment, and membership requires the point to lie in
    ``c + range(Q)``. Its support function is

    .. math:: h(d) = c \\cdot d + \\sqrt{d^T Q d}.

    Parameters
    ----------
    center : array_like, shape (n,)
        Centre c.
    shape : array_like, shape (n, n)
        Shape matrix Q, squared units; symmetric to within 1e-10 relative and with no eigenvalue
        below ``-1e-10 * max|Q|``. Tiny negative eigenvalues from rounding are set to zero.
    """

    def __init__(self, center: object, shape: object) -> None:
        center = as_finite_array(center, "center", (None,))
        n = center.shape[0]
        Q = as_finite_array(shape, "shape", (n, n))
        scale = float(np.abs(Q).max(initial=0.0))
        if np.abs(Q - Q.T).max(initial=0.0) > 1e-10 * max(scale, 1e-300):
            raise InvalidInputError(
                "Expected `shape` to be a symmetric matrix, got an asymmetric one."
            )
        Q = 0.5 * (Q + Q.T)
        eigenvalues, axes = np.linalg.eigh(Q)
        if eigenvalues.size and eigenvalues[0] < -1e-10 * scale:
            raise InvalidInputError(
                "Expected `shape` to be positive semidefinite, got smallest eigenvalue "
                f"{eigenvalues[0]:.3g}."
            )
        self._init(center, np.clip(eigenvalues, 0.0, None), axes)

    def _init(self, center: np.ndarray, eigenvalues: np.ndarray, axes: np.ndarray) -> None:
        self.center = center
        self.dim = center.shape[0]
        # Kept in the eigenbasis: support, membership and distance all decouple there.
        self._eigenvalues = eigenvalues
        self._axes = axes
        self.shape = (axes * eigenvalues) @ axes.T

    @classmethod
    def from_foci(cls, focus1: object, focus2: object, semi_major: float) -> Ellipsoid:
        """The locus ``{x : |x - f1| + |x - f2| <= 2 a}`` (paper eq. LocusEllipse).

        With ``c = |f2 - f1| / 2``, ``b^2 = a^2 - c^2`` and ``e`` the unit focal axis, it is the
        spheroid of centre ``(f1 + f2)/2`` and shape ``b^2 I + (a^2 - b^2) e e^T``; for unit
        ``p`` its support is ``p.x_c + sqrt(a^2 - |d_perp|^2)``, ``d_perp`` the part of
        ``d = (f2 - f1)/2`` normal to ``p``. ``a == c`` gives the segment between the foci.

        Parameters
        ----------
        focus1, focus2 : array_like, shape (n,)
            The foci, e.g. consecutive samples ``x_i`` and ``x_{i+1}`` of a trajectory.
        semi_major : float
            Semi-major axis ``a >= c``, e.g. ``L dt / 2`` for a speed bound L over a step dt.

        Raises
        ------
        InvalidInputError
            When ``semi_major`` is below half the focal distance (the set would be empty).
        """
        f1 = as_finite_array(focus1, "focus1", (None,))
        f2 = as_finite_array(focus2, "focus2", f1.shape)
        a = as_positive_float(semi_major, "semi_major", allow_zero=True)
        half = 0.5 * (f2 - f1)
        # hypot scales before it squares: np.linalg.norm loses digits once the squares are
        # subnormal (foci 1e-155 apart), and a user's a = |f2 - f1| / 2 must not fall below c.
        c = math.hypot(*half)
        if a < c:
            raise InvalidInputError(
                f"Expected `semi_major` to be at least half the focal distance {c!r}, got {a!r}."
            )
        n = f1.shape[0]
        # Build the eigenbasis directly so that b = 0 gives exact zero eigenvalues (a segment)
        # rather than rounding residue from eigh.
        axis = half / c if c > 0 else np.eye(n)[0]
        basis = np.linalg.qr(np.column_stack([axis, np.eye(n)]))[0][:, :n]
        basis[:, 0] = axis  # qr may flip its sign
        eigenvalues = np.full(n, max(a * a - c * c, 0.0))
        eigenvalues[0] = a * a
        ellipsoid = cls.__new__(cls)
        ellipsoid._init(0.5 * (f1 + f2), eigenvalues, basis)
        return ellipsoid

    @property
    def semi_axes(self) -> np.ndarray:
        """Semi-axis lengths, ascending, shape (n,); their directions are the columns of axes."""
        return np.sqrt(self._eigenvalues)

    @property
    def axes(self) -> np.ndarray:
        """Orthonormal principal directions as columns, shape (n, n)."""
        return self._axes.copy()

    def support(self, directions: object) -> np.ndarray:
        d = self._check_directions(directions)
        coordinates = d @ self._axes
        return d @ self.center + np.sqrt(coordinates**2 @ self._eigenvalues)

    def contains(self, points: object, atol: float = 0.0) -> np.ndarray:
        atol = as_positive_float(atol, "atol", allow_zero=True)
        y = (self._check_points(points) - self.center) @ self._axes
        inside = self._inside(y)
        if atol > 0 and not np.all(inside):
            inside[~inside] = _ellipsoid_distance(y[~inside], self._eigenvalues) <= atol
        return inside

    def distance(self, points: object) -> np.ndarray:
        """Euclidean distance to the ellipsoid, exact to rounding.

        Outside, the nearest point is ``z_i = lam_i y_i / (lam_i + t)`` in the eigenbasis (``y``
        the point, ``lam`` the eigenvalues of Q), with ``t >= 0`` the root of the secular
        equation ``sum_i lam_i y_i^2 / (lam_i + t)^2 = 1``, solved by Newton's method, which
        converges monotonically from the left because the function is convex and decreasing.
        """
        y = (self._check_points(points) - self.center) @ self._axes
        result = np.zeros(y.shape[:-1])
        outside = ~self._inside(y)
        result[outside] = _ellipsoid_distance(y[outside], self._eigenvalues)
        return result

    def _inside(self, y: np.ndarray) -> np.ndarray:
        flat = self._eigenvalues == 0
        lam = np.where(flat, 1.0, self._eigenvalues)
        form = np.where(flat, 0.0, y**2 / lam).sum(axis=-1)
        return (form <= 1.0) & np.all((y == 0) | ~flat, axis=-1)

    def __repr__(self) -> str:
        return f"Ellipsoid(center={self.center.tolist()}, shape={self.shape.tolist()})"


def _ellipsoid_distance(y: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Distance from points ``y`` (m, n), outside, to ``{z : sum z_i^2 / lam_i <= 1}``."""
    if y.shape[0] == 0:
        return np.zeros(0)
    # Work in units of the problem's size so that t, lam^3 and the slope neither under- nor
    # overflow for very small or very large sets.
    scale = max(float(np.sqrt(lam.max(initial=0.0))), float(np.abs(y).max()))
    if scale == 0:
        return np.zeros(len(y))
    y, lam = y / scale, lam / scale / scale
    weight = lam * y**2  # lam_i y_i^2
    # Each term alone reaches 1 at t = sqrt(lam_i)|y_i| - lam_i, and the others are >= 0, so
    # the largest of these is still left of the root.
    t = np.maximum((np.sqrt(lam) * np.abs(y) - lam).max(axis=-1), 0.0)
    positive = lam > 0
    # t = 0 stays the answer where only the flat coordinates are out of range.
    needs_root = np.where(positive, y**2 / np.where(positive, lam, 1.0), 0.0).sum(axis=-1) > 1.0
    active = needs_root.copy()
    for _ in range(_MAX_NEWTON_STEPS):
        if not np.any(active):
            break
        # Flat coordinates (lam_i = 0) contribute nothing; the guard keeps 0/0 out at t = 0.
        denominator = np.where(positive, lam + t[active][:, None], 1.0)
        f = (weight[active] / denominator**2).sum(axis=-1) - 1.0
        slope = -2.0 * (weight[active] / denominator**3).sum(axis=-1)
        step = -f / slope
        t[active] += step
        eps = np.finfo(float).eps
        done = (np.abs(step) <= 4 * eps * t[active]) | (np.abs(f) <= 8 * eps)
        active[np.flatnonzero(active)[done]] = False
    t = np.where(needs_root, t, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = t[:, None] / (lam + t[:, None])
    # Where lam_i + t == 0 the coordinate must vanish, so all of it is distance.
    ratio = np.where(lam + t[:, None] > 0, ratio, 1.0)
    return scale * np.linalg.norm(ratio * y, axis=-1)


class Polytope(ConvexSet):
    """A bounded full-dimensional convex polytope, held both as vertices and as halfspaces.

    Build it with :meth:`from_vertices` or :meth:`from_halfspaces`; the constructor takes the
    output of scipy's ``ConvexHull`` and is not meant to be called directly.

    Attributes
    ----------
    vertices : numpy.ndarray, shape (k, n)
        The extreme points, in the order scipy's ``ConvexHull`` lists them.
    """

    def __init__(self, hull: ConvexHull) -> None:
        self._hull = hull
        self.dim = hull.points.shape[1]
        self.vertices = hull.points[hull.vertices].copy()
        self.vertices.setflags(write=False)
        extent = float(np.ptp(self.vertices, axis=0).max())
        self._scale = max(extent, float(np.abs(self.vertices).max()))
        # Qhull triangulates facets, so coplanar triangles repeat the same halfspace.
        equations = _merge_rows(hull.equations, _MERGE_TOLERANCE * self._scale)
        self._A = equations[:, :-1] / np.linalg.norm(equations[:, :-1], axis=1, keepdims=True)
        self._b = -equations[:, -1] / np.linalg.norm(equations[:, :-1], axis=1)
        self._A.setflags(write=False)
        self._b.setflags(write=False)

    @classmethod
    def from_vertices(cls, points: object) -> Polytope:
        """The convex hull of points; only the extreme ones are kept as vertices.

        Parameters
        ----------
        points : array_like, shape (m, n)
            At least n + 1 affinely independent points, n >= 2.

        Raises
        ------
        InvalidInputError
            When the points do not span R^n (a lower-dimensional hull is not supported).
        """
        points = as_finite_array(points, "points", (None, None))
        m, n = points.shape
        if n < 2:
            raise InvalidInputError(f"Expected `points` to have dimension n >= 2, got n = {n}.")
        centred = points - points.mean(axis=0) if m else points
        scale = float(np.abs(points).max(initial=0.0))
        rank = np.linalg.matrix_rank(centred, tol=_MERGE_TOLERANCE * max(scale, 1e-300)) if m else 0
        if rank < n:
            raise InvalidInputError(
                f"Expected `points` to span R^{n} (a full-dimensional hull), got {m} points of "
                f"affine rank {rank}."
            )
        try:
            hull = ConvexHull(points)
        except QhullError as exc:
            raise InvalidInputError(
                f"Expected `points` to have a full-dimensional hull, Qhull failed: {exc}"
            ) from exc
        return cls(hull)

    @classmethod
    def from_halfspaces(cls, A: object, b: object) -> Polytope:
        """The polytope ``{x : A x <= b}``.

        Its interior point is the Chebyshev centre, from a linear program; vertices come from
        scipy's ``HalfspaceIntersection``. Redundant rows are dropped.

        Parameters
        ----------
        A : array_like, shape (m, n)
            Outward normals, any non-zero length, n >= 2.
        b : array_like, shape (m,)
            Offsets.

        Raises
        ------
        InvalidInputError
            When the set is empty, unbounded or not full-dimensional.
        """
        A = as_finite_array(A, "A", (None, None))
        m, n = A.shape
        b = as_finite_array(b, "b", (m,))
        if n < 2:
            raise InvalidInputError(f"Expected `A` to have n >= 2 columns, got n = {n}.")
        norms = np.linalg.norm(A, axis=1)
        zero = norms == 0
        if np.any(b[zero] < 0):
            raise InvalidInputError("Expected `A`, `b` to describe a nonempty set, got 0 <= b < 0.")
        A, b = A[~zero] / norms[~zero, None], b[~zero] / norms[~zero]
        # Bounded iff no direction escapes: maximise +-x_i over the set.
        for sign in (1.0, -1.0):
            for i in range(n):
                cost = np.zeros(n)
                cost[i] = -sign
                result = linprog(cost, A_ub=A, b_ub=b, bounds=[(None, None)] * n, method="highs")
                if result.status == 2:
                    raise InvalidInputError(
                        "Expected `A`, `b` to describe a nonempty set, got an empty one."
                    )
                if result.status == 3:
                    raise InvalidInputError(
                        "Expected `A`, `b` to describe a bounded set, got an unbounded one."
                    )
        # Chebyshev centre: the largest ball B(x, t) with a_i.x + t <= b_i.
        cost = np.zeros(n + 1)
        cost[-1] = -1.0
        result = linprog(
            cost,
            A_ub=np.column_stack([A, np.ones(len(A))]),
            b_ub=b,
            bounds=[(None, None)] * n + [(0, None)],
            method="highs",
        )
        if result.status != 0:
            raise InvalidInputError(
                f"Expected `A`, `b` to describe a nonempty bounded set, linprog says: "
                f"{result.message}"
            )
        centre, radius = result.x[:-1], result.x[-1]
        size = max(float(np.abs(centre).max()), radius)
        if radius <= _MERGE_TOLERANCE * max(size, 1e-300):
            raise InvalidInputError(
                "Expected `A`, `b` to describe a full-dimensional set, got an inscribed radius of "
                f"{radius:.3g}."
            )
        try:
            intersection = HalfspaceIntersection(np.column_stack([A, -b]), centre)
        except QhullError as exc:
            raise InvalidInputError(
                f"Expected `A`, `b` to describe a full-dimensional bounded set, Qhull failed: {exc}"
            ) from exc
        # Where more than n planes meet, Qhull reports the vertex once per dual facet.
        points = _merge_rows(intersection.intersections, _MERGE_TOLERANCE * max(size, 1.0))
        return cls(ConvexHull(points))

    @property
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` with unit-norm rows, one per facet, such that the set is ``A x <= b``."""
        return self._A.copy(), self._b.copy()

    @property
    def volume(self) -> float:
        """n-dimensional volume."""
        return float(self._hull.volume)

    def support(self, directions: object) -> np.ndarray:
        d = self._check_directions(directions)
        return (d @ self.vertices.T).max(axis=-1)

    def contains(self, points: object, atol: float = 0.0) -> np.ndarray:
        atol = as_positive_float(atol, "atol", allow_zero=True)
        x = self._check_points(points)
        worst = (x @ self._A.T - self._b).max(axis=-1)
        inside = worst <= 0
        # A point beyond some facet plane by more than atol is farther than atol from the set, so
        # only the points in between need the exact distance.
        unsure = ~inside & (worst <= atol)
        if np.any(unsure):
            inside[unsure] = self._outside_distance(x[unsure]) <= atol
        return inside

    def distance(self, points: object) -> np.ndarray:
        """Euclidean distance to the polytope, exact to rounding.

        The nearest point ``x + y`` minimises ``|y|`` subject to ``A y <= b - A x``, a least
        distance program that Lawson and Hanson reduce to one non-negative least-squares problem
        (their chapter 23), solved by ``scipy.optimize.nnls``; one small NNLS per point outside.
        """
        x = self._check_points(points)
        result = np.zeros(x.shape[:-1])
        outside = (x @ self._A.T - self._b).max(axis=-1) > 0
        result[outside] = self._outside_distance(x[outside])
        return result

    def _outside_distance(self, x: np.ndarray) -> np.ndarray:
        # LDP: min |y| s.t. G y >= h with G = -A, h = A x - b. With E = [G^T; h^T] and f = e_{n+1},
        # the NNLS residual r = E u - f gives y = -r[:n] / r[n].
        G = -self._A
        out = np.empty(len(x))
        for k, point in enumerate(x):
            h = self._A @ point - self._b
            E = np.vstack([G.T, h])
            f = np.zeros(self.dim + 1)
            f[-1] = 1.0
            u, _ = nnls(E, f)
            r = E @ u - f
            out[k] = np.linalg.norm(r[:-1]) / abs(r[-1])
        return out

    def __repr__(self) -> str:
        return f"Polytope({len(self.vertices)} vertices, {len(self._b)} facets, dim={self.dim})"


def _merge_rows(rows: np.ndarray, tolerance: float) -> np.ndarray:
    """Rows with near-duplicates (max-norm within ``tolerance`` of an earlier row) removed."""
    pairs = cKDTree(rows).query_pairs(tolerance, p=np.inf, output_type="ndarray")
    duplicate = np.zeros(len(rows), dtype=bool)
    duplicate[pairs.max(axis=1)] = True
    return rows[~duplicate]
