"""The OSQP calls of one control step, and fixed sparsity patterns whose values change in place.

``osqp.OSQP.update`` and ``solve`` check and copy more per call than a 10 Hz
controller with a fixed problem structure needs; :class:`ExtensionCalls`
makes the same calls on the extension object behind ``osqp.OSQP`` (same data,
same order, so the same iterates), and :func:`solver_calls` falls back to the
documented API whenever that object does not look as expected.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sparse

OSQP_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
OSQP_INFTY = float(osqp.constant("OSQP_INFTY"))


class FixedPattern:
    """Fixed sparsity pattern (``mask``) for a CSC matrix, so OSQP values can be
    updated in place (OSQP requires the pattern to stay the same)."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask_t = mask.T.copy()
        rows, cols = np.nonzero(mask)
        order = np.lexsort((rows, cols))
        self.rows, self.cols = rows[order], cols[order]
        self.shape = mask.shape

    def csc(self, dense: np.ndarray) -> sparse.csc_matrix:
        return self.csc_from_values(self.values(dense))

    def csc_from_values(self, data: np.ndarray) -> sparse.csc_matrix:
        """The matrix from its values in CSC order (``values()`` order)."""
        mat = sparse.csc_matrix((np.array(data, dtype=float), (self.rows, self.cols)), shape=self.shape)
        # csc_matrix drops nothing here, but sums duplicates; keep explicit zeros
        mat.sort_indices()
        return mat

    def values(self, dense: np.ndarray) -> np.ndarray:
        return dense.T[self.mask_t]


class SolverCalls:
    """The per-step OSQP calls through the documented ``osqp.OSQP`` API."""

    def __init__(self, solver: osqp.OSQP) -> None:
        self.solver = solver

    def update(self, px: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               ax: np.ndarray | None) -> None:
        data = dict(Px=px, q=q, l=lower, u=upper)
        if ax is not None:
            data["Ax"] = ax
        self.solver.update(**data)

    def warm_start(self, x: np.ndarray) -> None:
        self.solver.warm_start(x=x)

    def solve(self) -> tuple[int, str, float, int, np.ndarray | None]:
        """``(status_val, status, solve_time [s], iterations, x)``."""
        result = self.solver.solve(raise_error=False)
        info = result.info
        return int(info.status_val), str(info.status), float(info.solve_time), int(info.iter), result.x


class ExtensionCalls(SolverCalls):
    """The same calls on the extension object behind ``osqp.OSQP`` (``OSQP._solver``; undocumented).

    ``osqp.OSQP.update`` and ``solve`` (osqp 1.x) wrap these methods with
    per-call work this controller does not need: ``l``/``u`` clamped to
    ``+-OSQP_INFTY`` (the caller clamps whenever a bound could exceed it), a
    cache for derivatives (never taken here) and a namespace copy of every
    ``info`` field. The calls keep the wrapper's order (vectors, then
    matrices: ``update_data_mat`` rescales all data) and arguments, so OSQP
    sees exactly the same data. :func:`solver_calls` falls back to the
    documented API when the object is missing, and the controller does when a
    call's signature no longer fits (``TypeError``).
    """

    def __init__(self, solver: osqp.OSQP, ext: object) -> None:
        super().__init__(solver)
        self.ext = ext

    def update(self, px: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               ax: np.ndarray | None) -> None:
        self.ext.update_data_vec(q=q, l=lower, u=upper)
        self.ext.update_data_mat(P_x=px, P_i=None, A_x=ax, A_i=None)

    def warm_start(self, x: np.ndarray) -> None:
        self.ext.warm_start(x, None)

    def solve(self) -> tuple[int, str, float, int, np.ndarray | None]:
        ext = self.ext
        ext.solve()
        info = ext.info
        return info.status_val, info.status, info.solve_time, info.iter, ext.solution.x


EXTENSION_METHODS = ("update_data_vec", "update_data_mat", "warm_start", "solve")


def solver_calls(solver: osqp.OSQP) -> SolverCalls:
    """The fast calls when the extension object looks as expected, else the documented API."""
    ext = getattr(solver, "_solver", None)
    if ext is not None and all(callable(getattr(ext, name, None)) for name in EXTENSION_METHODS):
        return ExtensionCalls(solver, ext)
    return SolverCalls(solver)
