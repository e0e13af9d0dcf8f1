"""Linearised nonconvex constraints with virtual controls, built once as cvxpy Parameters.

For a constraint ``g(z) <= 0`` given with a Jacobian, the subproblem holds

.. math:: c + \\sum_v D_v\\, \\mathrm{vec}(v) \\le \\nu, \\qquad
          c = g(z_{ref}) - D\\, z_{ref}, \\qquad \\nu \\ge 0,

(``= nu`` with ``nu`` free for an equality) rather than ``g(z_ref) + D (z - z_ref)``: a Parameter
times ``z - z_ref`` with ``z_ref`` a Parameter would not be DPP. ``c`` and ``D`` are Parameters;
``D`` is either one dense block per variable or, with a fixed sparsity pattern, a vector holding the
structural nonzeros, applied as ``S @ multiply(d, z[cols])`` with the constant 0/1 matrix ``S``
summing the entries of each row.
"""

from __future__ import annotations

from collections.abc import Mapping

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..errors import InvalidInputError
from .problem import NonconvexConstraint

__all__ = ["SPARSE_ENTRY_LIMIT", "Linearization"]

#: Most structural Jacobian nonzeros of one constraint in the sparse form. cvxpy's parametrised
#: (DPP) compile of ``multiply(d, z)`` with a Parameter ``d`` of ``n`` entries takes memory
#: growing like ``n^2`` (cvxpy 1.9.4, ``get_problem_data``, one constraint: 0.16 GB at 3000,
#: 0.37 GB at 6000, 1.2 GB at 12000; 49152 asked for an 18 GiB index array, and a sparse
#: Parameter matrix instead took 6.2 GB there): beyond this the build would exhaust the memory
#: of a common machine, so it is refused with the numbers.
SPARSE_ENTRY_LIMIT = 16_000


def _flat(value: object) -> np.ndarray:
    return np.asarray(value, dtype=float).reshape(-1)


class Linearization:
    """One nonconvex constraint's linear (or user-model) form, virtual control and penalty.

    Parameters
    ----------
    constraint : NonconvexConstraint
        The constraint.
    name : str
        Its name, for messages and Parameter names.
    size : int
        Number ``m`` of scalar constraints, ``g(z).size``.
    reference : mapping, optional
        A point at which ``jac`` may be evaluated to detect its sparsity: when ``sparsity`` is
        not given and ``jac`` returns a scipy sparse matrix (or sparse blocks) there, its stored
        entries (explicit zeros included) are the pattern, so that the fast sparse form is the
        default whenever the user's Jacobian is sparse. A dense ndarray keeps the dense form.
        The Jacobian so evaluated is also the first linearisation's, when :meth:`set` is called
        at this same mapping (the initial point): ``jac`` is not called twice there.
    """

    def __init__(
        self,
        constraint: NonconvexConstraint,
        name: str,
        size: int,
        reference: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        self.constraint = constraint
        self.name = name
        self.size = size
        self.kind = constraint.kind
        variables = constraint.variables
        self._offsets = np.cumsum([0] + [v.size for v in variables])
        self._pattern: sp.csr_matrix | None = None
        self._first_jacobian: tuple[Mapping[str, np.ndarray], object] | None = None
        sparsity = constraint.sparsity
        if sparsity is None and constraint.jac is not None and reference is not None:
            raw = constraint.jac(reference)  # type: ignore[misc]
            self._first_jacobian = (reference, raw)
            sparsity = _detected_pattern(raw)
        if constraint.model is not None:
            self.mode = "model"
            expression = cp.vec(constraint.model, order="C")
            if expression.size != size:
                raise InvalidInputError(
                    f"Expected `model` of nonconvex constraint {name!r} to have {size} entries, "
                    f"like `fun`, got {expression.size}."
                )
        else:
            self._constant = cp.Parameter(size, name=f"{name}_const")
            if sparsity is None:
                self.mode = "dense"
                self._blocks = [
                    cp.Parameter((size, v.size), name=f"{name}_jac_{v.name()}") for v in variables
                ]
                expression = self._constant + sum(
                    block @ cp.vec(v, order="C")
                    for block, v in zip(self._blocks, variables, strict=True)
                )
            else:
                self.mode = "sparse"
                pattern = sp.csr_matrix(sparsity, dtype=float)
                if pattern.shape[0] != size:
                    raise InvalidInputError(
                        f"Expected `sparsity` of nonconvex constraint {name!r} to have {size} "
                        f"rows, like `fun`, got {pattern.shape[0]}."
                    )
                pattern.sort_indices()
                pattern.data[:] = 1.0
                self._pattern = pattern
                rows, cols = pattern.nonzero()
                self._rows, self._cols = rows, cols
                nnz = rows.size
                if nnz > SPARSE_ENTRY_LIMIT:
                    raise InvalidInputError(
                        f"Expected nonconvex constraint {name!r} to have at most "
                        f"{SPARSE_ENTRY_LIMIT} structural Jacobian nonzeros (cvxpy's "
                        f"parametrised compile needs memory growing with their square: about "
                        f"1.2 GB at 12000), got {nnz}: make the constraint smaller or split it."
                    )
                self._entries = cp.Parameter(nnz, name=f"{name}_jac") if nnz else None
                expression = self._constant
                if nnz:
                    stacked = [cp.vec(v, order="C") for v in variables]
                    z = stacked[0] if len(stacked) == 1 else cp.hstack(stacked)
                    rowsum = sp.csr_matrix((np.ones(nnz), (rows, np.arange(nnz))), (size, nnz))
                    expression = expression + rowsum @ cp.multiply(self._entries, z[cols])
        self.expression: cp.Expression = expression
        self.virtual = cp.Variable(size, nonneg=self.kind == "ineq", name=f"nu_{name}")
        if self.kind == "ineq":
            self.constraints = [expression <= self.virtual]
            l1 = cp.sum(self.virtual)
        else:
            self.constraints = [expression == self.virtual]
            l1 = cp.norm1(self.virtual)
        self.penalty: cp.Expression = constraint.weight * l1

    def evaluate(self, values: Mapping[str, np.ndarray], computed: object = None) -> np.ndarray:
        """The true ``g`` at ``values``, shape ``(m,)``, checked.

        ``computed`` is ``fun(values)`` when the caller already has it (then ``fun`` is not
        called again).
        """
        try:
            g = _flat(self.constraint.fun(values) if computed is None else computed)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"Expected `fun` of nonconvex constraint {self.name!r} to return a numeric array, "
                f"got an error: {exc}"
            ) from exc
        if g.size != self.size or not np.all(np.isfinite(g)):
            raise InvalidInputError(
                f"Expected `fun` of nonconvex constraint {self.name!r} to return {self.size} "
                f"finite values, got {g.size} values"
                + ("" if g.size != self.size else " with NaN or infinity")
                + "."
            )
        return g

    def violation(self, g: np.ndarray) -> np.ndarray:
        """Entrywise violation of ``g <= 0`` or ``g = 0``."""
        return np.maximum(g, 0.0) if self.kind == "ineq" else np.abs(g)

    def model_violation(self) -> np.ndarray:
        """Entrywise violation of the linearised constraint at the subproblem's solution."""
        return self.violation(_flat(self.expression.value))

    def virtual_norm(self) -> float:
        """``||nu||_1`` at the subproblem's solution."""
        return float(np.sum(np.abs(self.virtual.value)))

    def set(self, reference: Mapping[str, np.ndarray], g_ref: np.ndarray) -> None:
        """Linearise at ``reference`` where ``g = g_ref`` (nothing to do for a user model)."""
        if self.mode == "model":
            return
        ref = np.concatenate([_flat(reference[v.name()]) for v in self.constraint.variables])
        jacobian = self._jacobian(reference)
        if self.mode == "dense":
            for k, block in enumerate(self._blocks):
                block.value = jacobian[:, self._offsets[k] : self._offsets[k + 1]]
            self._constant.value = g_ref - jacobian @ ref
        else:
            if self._entries is not None:
                self._entries.value = self._pattern_entries(jacobian)
            self._constant.value = g_ref - jacobian @ ref

    def _jacobian(self, reference: Mapping[str, np.ndarray]) -> np.ndarray | sp.csr_matrix:
        """The stacked Jacobian at ``reference``: dense, or CSR in sparse mode; checked."""
        variables = self.constraint.variables
        n = int(self._offsets[-1])
        first, self._first_jacobian = self._first_jacobian, None
        if first is not None and first[0] is reference:
            raw = first[1]
        else:
            raw = self.constraint.jac(reference)  # type: ignore[misc]
        label = f"`jac` of nonconvex constraint {self.name!r}"
        sparse = self.mode == "sparse"
        if isinstance(raw, (list, tuple)):
            if len(raw) != len(variables):
                raise InvalidInputError(
                    f"Expected {label} to return {len(variables)} blocks, one per variable, "
                    f"got {len(raw)}."
                )
            blocks = []
            for block, v in zip(raw, variables, strict=True):
                if sp.issparse(block):
                    block = block if sparse else block.toarray()
                else:
                    block = np.asarray(block, dtype=float)
                    if block.ndim == 1 and self.size == 1:
                        block = block[None, :]
                if block.shape != (self.size, v.size):
                    raise InvalidInputError(
                        f"Expected {label} to return a block of shape ({self.size}, {v.size}) for "
                        f"variable {v.name()!r}, got {block.shape}."
                    )
                blocks.append(block)
            matrix = sp.hstack(blocks, format="csr") if sparse else np.hstack(blocks)
        else:
            if sp.issparse(raw):
                matrix = sp.csr_matrix(raw, dtype=float) if sparse else raw.toarray()
            else:
                matrix = np.asarray(raw, dtype=float)
                if matrix.ndim == 1 and self.size == 1:
                    matrix = matrix[None, :]
                if sparse:
                    matrix = sp.csr_matrix(matrix)
            if matrix.shape != (self.size, n):
                raise InvalidInputError(
                    f"Expected {label} to return shape ({self.size}, {n}), got {matrix.shape}."
                )
        data = matrix.data if sparse else matrix
        if not np.all(np.isfinite(data)):
            raise InvalidInputError(
                f"Expected {label} to return finite values, got NaN or infinity."
            )
        if sparse and not self._has_pattern_structure(matrix):
            outside = matrix - matrix.multiply(self._pattern)
            if outside.count_nonzero():
                raise InvalidInputError(
                    f"Expected {label} to be zero outside `sparsity`, got "
                    f"{outside.count_nonzero()} nonzero entries outside the pattern."
                )
        return matrix

    def _has_pattern_structure(self, matrix: sp.csr_matrix) -> bool:
        """Whether ``matrix`` stores exactly the pattern's entries, in its order.

        A Jacobian built the same way at every reference does (the usual case, above all when
        the pattern was detected from it): then nothing lies outside the pattern and its
        ``data`` are the entries, so the sparse subtraction and the fancy indexing that any other
        Jacobian needs (about half of a linearisation's own time) are skipped.
        """
        pattern = self._pattern
        assert pattern is not None
        return (
            matrix.has_canonical_format
            and np.array_equal(matrix.indptr, pattern.indptr)
            and np.array_equal(matrix.indices, pattern.indices)
        )

    def _pattern_entries(self, matrix: sp.csr_matrix) -> np.ndarray:
        """The values of ``matrix`` at the pattern's entries, in the pattern's (CSR) order."""
        if self._has_pattern_structure(matrix):
            return matrix.data.copy()
        return np.asarray(matrix[self._rows, self._cols]).reshape(-1)


def _detected_pattern(raw: object) -> sp.csr_matrix | None:
    """The stored-entry pattern of ``raw``, a value of ``jac``, or None if it is dense."""
    blocks = list(raw) if isinstance(raw, (list, tuple)) else [raw]
    if not blocks or not all(sp.issparse(b) for b in blocks):
        return None
    try:
        matrix = sp.hstack([sp.csr_matrix(b) for b in blocks], format="csr")
    except ValueError:
        return None  # inconsistent shapes: the checks of the first linearisation report it
    pattern = matrix.copy()
    pattern.data = np.ones_like(pattern.data)  # explicit zeros count: they are structural
    return pattern
