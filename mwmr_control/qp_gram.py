"""The condensed MPC's cost from one small Gram matrix: the linear map from the prediction to ``P`` and ``q``.

See :class:`GramMap` for the derivation; :mod:`mwmr_control.mpc` uses it on
every step where the horizon and the data allow (otherwise it builds ``Z``).
"""

from __future__ import annotations

import numpy as np


class GramMap:
    """The linear map from the prediction's weighted Gram matrices to ``P``'s values and ``q``.

    Derivation (one step; ``j = 0..Np-1`` predicts ``x_{k+1+j}``, block
    ``i = 0..Nc-1`` of the decision vector is ``du_i`` (4,)). Every ``H_j``
    is ``D(phi_j) K0`` with ``K0 = T J_r M^-1`` (3, 4), so ``du_i`` enters
    the prediction only through ``K0 du_i`` and ``Z = R (I_Nc kron K0)``
    with ``R`` (6 Np, 3 Nc). By :meth:`NominalDynamics.planar_step` the
    planar rows of ``R`` for step ``j`` and block ``i`` are the 2x2 matrix
    ``M(s) = [[Re s, -Im s], [Im s, Re s]]`` of one complex number,
    ``s = C_ji`` (position) or ``S_ji`` (velocity), and its yaw rows are
    reals ``rho_ji`` (heading) and ``r_ji`` (rate) that do not depend on
    the step's data (the yaw entry of ``G22`` is a constant).

    Let ``X`` (2 Np, Nc + 1) stack, per step, the position row
    ``(C_j0 .. C_j,Nc-1, eps_p)`` and the velocity row ``(S_j0 .., eps_v)``,
    ``eps`` the planar tracking error ``x_free - r`` as ``x + i y``; ``Xr``
    is ``X`` seen as real (column ``2m`` = ``Re X[:, m]``, called ``rm``;
    ``2m + 1`` = ``Im X[:, m]``, ``im``); ``Gx = Xr^T diag(w_x) Xr`` and
    ``Gy = Xr^T diag(w_y) Xr`` with ``(w_x, w_y)`` the state weights
    ``(q_x, q_y)`` on position rows, ``(q_vx, q_vy)`` on velocity rows.
    Entry by entry, with ``a = a_r + i a_i`` and ``b = b_r + i b_i``,

        M(a)^T diag(w_x, w_y) M(b) = [[ w_x a_r b_r + w_y a_i b_i,  -w_x a_r b_i + w_y a_i b_r],
                                      [-w_x a_i b_r + w_y a_r b_i,   w_x a_i b_i + w_y a_r b_r]],

    so, summing over the rows of ``X``, the planar block ``(i, k)`` of
    ``R^T Q R`` is

        [[ Gx[ri, rk] + Gy[ii, ik],  -Gx[ri, ik] + Gy[ii, rk]],
         [-Gx[ii, rk] + Gy[ri, ik],   Gx[ii, ik] + Gy[ri, rk]]]

    and, as ``M(a)^T diag(w_x, w_y) (e_r, e_i) = (w_x a_r e_r + w_y a_i e_i,
    -w_x a_i e_r + w_y a_r e_i)`` and column ``N = Nc`` of ``X`` holds
    ``eps``, the planar part of block ``i`` of ``R^T Q eps`` is
    ``(Gx[ri, rN] + Gy[ii, iN], -Gx[ii, rN] + Gy[ri, iN])``.
    The yaw parts are ``Omega_ik = sum_j (q_phi rho_ji rho_jk + q_omega r_ji
    r_jk)``, a constant, and ``mu_i = sum_j (q_phi rho_ji e_phi_j +
    q_omega r_ji e_omega_j)``, linear in the yaw errors. With
    ``P = 2 (I kron K0)^T R^T Q R (I kron K0) + 2 Pbar`` and
    ``q = 2 (I kron K0)^T R^T Q eps``, both are linear in the features
    ``f = (Gx, Gy, (e_phi_j, e_omega_j)_j, 1)``: ``(P values, q) =
    matrix @ f``. With ``w_x = w_y`` (equal x and y weights, the usual case)
    ``Gx = Gy`` and their coefficients are added: one Gram matrix per step.

    Parameters
    ----------
    k0 : numpy.ndarray, shape (3, 4)
        ``T J_r M^-1`` [m/s, m/s, rad/s per N m].
    yaw_rate_sens, yaw_sens : numpy.ndarray, shape (Np, Nc)
        ``r`` and ``rho``: yaw rate and heading per unit of ``K0[2] du_i``.
    state_weights : sequence of 6 float
        Diagonal of ``Q`` per step.
    input_rate_weights : numpy.ndarray, shape (4 Nc,)
        Diagonal of ``Pbar``.
    p_rows, p_cols : numpy.ndarray
        ``P``'s upper-triangle entries in CSC order.
    """

    def __init__(self, k0: np.ndarray, yaw_rate_sens: np.ndarray, yaw_sens: np.ndarray,
                 state_weights: tuple[float, ...], input_rate_weights: np.ndarray,
                 p_rows: np.ndarray, p_cols: np.ndarray) -> None:
        np_, nc = yaw_sens.shape
        w = [float(v) for v in state_weights]
        self.isotropic = w[0] == w[1] and w[3] == w[4]
        self.side = 2 * (nc + 1)
        gram = self.side * self.side
        self.n_grams = 1 if self.isotropic else 2
        self.yaw_offset = self.n_grams * gram
        self.n_features = self.yaw_offset + 2 * np_ + 1
        self.n_values = len(p_rows)
        self.weights_x = np.tile([w[0], w[3]], np_)[:, None]  # X rows: position, velocity, per step
        self.weights_y = np.tile([w[1], w[4]], np_)[:, None]
        self.max_weight = max(w)
        self._y_offset = 0 if self.isotropic else gram
        self.matrix = np.zeros((self.n_values + 4 * nc, self.n_features))
        omega = w[2] * yaw_sens.T @ yaw_sens + w[5] * yaw_rate_sens.T @ yaw_rate_sens
        for row, (r, c) in enumerate(zip(p_rows.tolist(), p_cols.tolist())):
            self._hessian_row(row, r, c, k0, omega[r // 4, c // 4], input_rate_weights)
        for i in range(nc):
            for p in range(4):
                self._gradient_row(self.n_values + 4 * i + p, i, p, nc, k0, w, yaw_rate_sens, yaw_sens)

    def bounds_output(self, magnitude: float) -> bool:
        """True when ``matrix @ f`` is finite for every rollout with ``sum |values| <= magnitude``.

        Then every entry of ``Gx``, ``Gy`` is at most ``max_weight *
        magnitude^2`` (a sum of products bounded by the square of the sum),
        every yaw feature at most ``magnitude``, and each output at most
        ``n_features * max|matrix|`` times the largest feature.
        """
        largest_feature = max(self.max_weight * magnitude * magnitude, magnitude, 1.0)
        return self.n_features * float(np.max(np.abs(self.matrix))) * largest_feature < 1e300

    def _gx(self, a: int, b: int) -> int:
        return a * self.side + b

    def _gy(self, a: int, b: int) -> int:
        return self._y_offset + a * self.side + b

    def _hessian_row(self, row: int, r: int, c: int, k0: np.ndarray, omega_ik: float, pbar: np.ndarray) -> None:
        """Coefficients of ``P[r, c]``: ``2 sum_ab Gxy_ik[a, b] K0[a, p] K0[b, q]`` + constants."""
        (i, p), (k, q) = divmod(r, 4), divmod(c, 4)
        ri, ii, rk, ik = 2 * i, 2 * i + 1, 2 * k, 2 * k + 1
        xx, xy = 2.0 * k0[0, p] * k0[0, q], 2.0 * k0[0, p] * k0[1, q]
        yx, yy = 2.0 * k0[1, p] * k0[0, q], 2.0 * k0[1, p] * k0[1, q]
        m = self.matrix[row]
        for index, coefficient in ((self._gx(ri, rk), xx), (self._gy(ii, ik), xx),
                                   (self._gx(ri, ik), -xy), (self._gy(ii, rk), xy),
                                   (self._gx(ii, rk), -yx), (self._gy(ri, ik), yx),
                                   (self._gx(ii, ik), yy), (self._gy(ri, rk), yy)):
            m[index] += coefficient
        m[-1] = 2.0 * omega_ik * k0[2, p] * k0[2, q] + (2.0 * pbar[r] if r == c else 0.0)

    def _gradient_row(self, row: int, i: int, p: int, nc: int, k0: np.ndarray, w: list[float],
                      yaw_rate_sens: np.ndarray, yaw_sens: np.ndarray) -> None:
        """Coefficients of ``q[4 i + p]``: ``2 (g_x K0[0, p] + g_y K0[1, p] + mu_i K0[2, p])``."""
        ri, ii, rn, in_ = 2 * i, 2 * i + 1, 2 * nc, 2 * nc + 1
        m = self.matrix[row]
        for index, coefficient in ((self._gx(ri, rn), k0[0, p]), (self._gy(ii, in_), k0[0, p]),
                                   (self._gx(ii, rn), -k0[1, p]), (self._gy(ri, in_), k0[1, p])):
            m[index] += 2.0 * coefficient
        m[self.yaw_offset : self.yaw_offset + 2 * len(yaw_sens) : 2] = 2.0 * k0[2, p] * w[2] * yaw_sens[:, i]
        m[self.yaw_offset + 1 : self.yaw_offset + 2 * len(yaw_sens) : 2] = 2.0 * k0[2, p] * w[5] * yaw_rate_sens[:, i]
