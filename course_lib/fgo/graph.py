"""The factor graph: factors over N epoch state blocks, solved as sparse nonlinear least squares
(course_lib.fgo, floor 2b). Derived in notebooks/12_factor_graphs.ipynb.

    prior             r = R (x_k[idx] - m)                       R^T R = Sigma^{-1}
    pseudorange       r = (||p_sat - p_k|| + sagnac + b_s,k - rho) / sigma_rho      (gnss.pseudorange)
    pseudorange rate  r = (rho_dot(p_k, v_k, d_k) - rho_dot_meas) / sigma           (gnss.pseudorange_rate)
    constant velocity r = W ([p; v]_{k+1} - F [p; v]_k),  F = [[I, dt I], [0, I]], W^T W = Q^{-1}
    clock             r = W ([b; d]_{k+1} - F_c [b; d]_k)   (clock-drift random walk, process.clock_q)
    Doppler velocity  r = W_v (p_{k+1} - p_k - dt v_dop,k)      (between-factor as in GraphGNSSLib)
    IMU               r = W (x_{k+1} - f_INS(x_k, imu))         (mechanized increments, GNSS/INS)

Each kind is one FactorKind (kinds.py), evaluated by one numpy call; the graph keeps the assembly
plans (normal.py) and the IRLS weights beside the kinds, never on them.
"""
from __future__ import annotations

import re

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .. import gnss
from .._validate import as_array
from ..process import clock_q, white_acceleration_q
from .kinds import FactorKind, eval_pseudorange, eval_pseudorange_rate, process_whiteners, whiteners
from .layout import FgoError, StateLayout
from .normal import KindPlan

__all__ = ["FactorGraph", "DENSE_MAX"]

DENSE_MAX = 400_000
"""Graphs with m * n at most this get a dense Jacobian (sliding windows); larger ones CSR."""


class FactorGraph:
    """Factors over N epoch state blocks (layout), solved as sparse nonlinear least squares.

    Build with the add_* methods, then `solve(graph, x0)`. residual(x) / jacobian(x) / linear_solver
    are what course_lib.optim calls; the state vector x (N * nx,) is ordered epoch by epoch.
    """

    def __init__(self, n_epochs: int, layout: StateLayout):
        n_epochs = int(n_epochs)
        if n_epochs < 1:
            raise FgoError(f"a factor graph needs at least one epoch of states, got n_epochs={n_epochs}")
        self.N, self.layout = n_epochs, layout
        self.nx = layout.nx
        self.n = self.N * self.nx
        self.kinds: list[FactorKind] = []
        self._plans: list = []          # KindPlan of each kind (normal.py), made by finalize()
        self._sqrt_w: list = []         # IRLS: sqrt of each kind's row weights (None: all ones)
        self._ready = False
        self._cache_x = None
        self._last_J = None
        self._ab_for = None

    # ---- adding factors ----------------------------------------------------------------------
    def _epochs(self, name, epochs) -> np.ndarray:
        e = np.atleast_1d(np.asarray(epochs, dtype=np.int64))
        if e.size and (e.min() < 0 or e.max() >= self.N):
            raise ValueError(f"{name}: epoch indices must lie in [0, {self.N}), got [{e.min()}, {e.max()}]")
        return e

    def add_factor_kind(self, kind: FactorKind) -> FactorKind:
        """Append a FactorKind (empty kinds are ignored); returns it."""
        if kind.n_rows:
            self.kinds.append(kind)
            self._sqrt_w.append(None)
            self._ready = False
        return kind

    _add = add_factor_kind

    def kind(self, name: str) -> FactorKind:
        """The first factor kind called `name` ('pseudorange', 'clock', ...), or KeyError."""
        for k in self.kinds:
            if k.name == name:
                return k
        raise KeyError(f"no factor kind {name!r}; the graph has {[k.name for k in self.kinds]}")

    def add_linear(self, name: str, epochs_cols, M, c, dim: int, loss=None, epochs=None) -> FactorKind:
        """Generic linear factors r_f = M_f x[cols_f] - c_f (already whitened).

        epochs_cols (F, m) global columns, M (F, dim, m), c (F, dim)."""
        cols = np.asarray(epochs_cols, dtype=np.int64)
        F, m = cols.shape
        M = np.asarray(M, dtype=float).reshape(F, dim, m)
        c = np.asarray(c, dtype=float).reshape(F, dim)
        if not np.all(np.isfinite(c)):
            f = int(np.argmax(~np.all(np.isfinite(c), axis=1)))
            raise ValueError(f"{name}: measurement contains NaN or inf (factor {f}"
                             + (f", epoch {int(epochs[f])})" if epochs is not None else ")"))
        if m > 1 and not np.all(cols[:, 1:] > cols[:, :-1]):
            order = np.argsort(cols, axis=1, kind="stable")
            cols = np.take_along_axis(cols, order, axis=1)
            M = np.take_along_axis(M, order[:, None, :], axis=2)
        rows_cols = np.repeat(cols, dim, axis=0)
        return self._add(FactorKind(name, rows_cols, dim, loss, M=M.reshape(F * dim, m), c=c.ravel(),
                               epochs=epochs))

    def add_prior(self, epochs, components, mean, Sigma, *, loss=None, name: str = "prior") -> FactorKind:
        """Prior (unary) factors r = W (x_k[idx] - mean_k) on the given epochs.

        components: 'pos', 'vel', 'clock', 'bias', 'drift', 'posvel', 'all' or offsets;
        mean (q,) or (F, q); Sigma: sigma scalar / (q,) sigmas / (q, q) or (F, q, q) covariance.
        A loosely coupled GNSS FGO is a prior on 'pos' at every epoch (position fixes)."""
        e = self._epochs(name, epochs)
        idx = self.layout.indices(components)
        q = idx.size
        mean = as_array(f"{name} mean", np.broadcast_to(np.asarray(mean, dtype=float), (e.size, q)) if
                        np.ndim(mean) <= 1 else mean, shape=(e.size, q), finite=False)
        W = whiteners(Sigma, e.size, q, name)
        cols = e[:, None] * self.nx + idx[None, :]
        c = np.einsum("fij,fj->fi", W, mean)
        return self.add_linear(name, cols, W, c, q, loss, epochs=e)

    def add_position(self, epochs, pos_ecef_m, Sigma_m, *, loss=None) -> FactorKind:
        """Position fixes (loosely coupled GNSS): a prior on p_k with covariance Sigma_m."""
        return self.add_prior(epochs, "pos", pos_ecef_m, Sigma_m, loss=loss, name="position")

    def _sys_index(self, meas: gnss.GnssMeasurements, rows) -> np.ndarray:
        systems = np.asarray(self.layout.systems)
        s = meas.system[rows]
        missing = np.setdiff1d(np.unique(s), systems)
        if missing.size:
            raise ValueError(f"the measurements have constellation(s) {missing.tolist()} without a clock bias in "
                             f"the state (layout systems {list(self.layout.systems)})")
        order = np.argsort(systems)
        return order[np.searchsorted(systems[order], s)]

    def _check_meas(self, meas, name):
        if not isinstance(meas, gnss.GnssMeasurements):
            raise TypeError(f"{name}: measurements must be a GnssMeasurements, got {type(meas).__name__}")
        if meas.n_epochs != self.N:
            raise ValueError(f"{name}: the measurements have {meas.n_epochs} epochs, the graph {self.N}")

    def add_pseudorange(self, meas: gnss.GnssMeasurements, *, loss=None, rows=None) -> FactorKind:
        """Pseudorange factors, one per row with a finite pr_m (NaN = missing), sigma = sigma_pr_m.

        r = (gnss.pseudorange(p_k, b_s,k, p_sat) - rho) / sigma_rho, touching [p_k, b_s,k]."""
        self._check_meas(meas, "pseudorange")
        ok = np.isfinite(meas.pr_m) if rows is None else np.asarray(rows, bool) & np.isfinite(meas.pr_m)
        rows_i = np.flatnonzero(ok)
        rows_i = rows_i[np.lexsort((meas.system[rows_i], meas.epoch[rows_i]))]  # equal columns contiguous
        sv_pos = meas.pos_sv_ecef_m[rows_i]
        if not np.all(np.isfinite(sv_pos)):
            i = rows_i[int(np.argmax(~np.all(np.isfinite(sv_pos), axis=1)))]
            raise ValueError(f"pseudorange: satellite position is NaN at row {i} (epoch {meas.epoch[i]}, "
                             f"{meas.sv[i]}) although its pseudorange is given")
        ep = meas.epoch[rows_i]
        s = self._sys_index(meas, rows_i)
        base = ep * self.nx
        cols = np.column_stack([base, base + 1, base + 2, base + self.layout.bias.start + s])
        z = meas.pr_m[rows_i]
        inv_sigma = 1.0 / meas.sigma_pr_m[rows_i]
        kind = FactorKind("pseudorange", cols, 1, loss, evaluator=eval_pseudorange, epochs=ep,
                     data=dict(sv_pos=sv_pos, z=z, inv_sigma=inv_sigma, row=rows_i))
        return self._add(kind)

    def add_pseudorange_rate(self, meas: gnss.GnssMeasurements, *, loss=None, los_pos_ecef_m=None) -> FactorKind:
        """Pseudorange-rate (Doppler) factors, one per row with a finite prr_mps.

        r = (gnss.pseudorange_rate(p_k, v_k, d_k, p_sat, v_sat) - rho_dot) / sigma, touching
        [p_k, v_k, d_k]. los_pos_ecef_m (N, 3): evaluate the model at these fixed receiver
        positions instead of p_k (the line of sight frozen, as linearized Doppler factors do); the
        factor is then linear in [v_k, d_k]."""
        self._check_meas(meas, "pseudorange rate")
        L = self.layout
        if not (L.velocity and L.drift):
            raise FgoError("pseudorange-rate factors need velocity and clock drift in the state")
        rows_i = np.flatnonzero(np.isfinite(meas.prr_mps))
        sv_pos, sv_vel = meas.pos_sv_ecef_m[rows_i], meas.vel_sv_ecef_mps[rows_i]
        if not (np.all(np.isfinite(sv_pos)) and np.all(np.isfinite(sv_vel))):
            raise ValueError("pseudorange rate: satellite position or velocity is NaN on a row with a "
                             "finite pseudorange rate")
        ep = meas.epoch[rows_i]
        base = ep * self.nx
        z = meas.prr_mps[rows_i]
        inv_sigma = 1.0 / meas.sigma_prr_mps[rows_i]
        if los_pos_ecef_m is not None:
            p_fix = as_array("los_pos_ecef_m", los_pos_ecef_m, shape=(self.N, 3))[ep]
            cols = np.column_stack([base + 3, base + 4, base + 5, base + L.i_drift])
            rate0, _, J_vel = gnss.pseudorange_rate(p_fix, np.zeros_like(p_fix), np.zeros(ep.size), sv_pos, sv_vel)
            M = np.column_stack([J_vel, np.ones(ep.size)]) * inv_sigma[:, None]
            c = (z - rate0) * inv_sigma
            return self.add_linear("pseudorange rate", cols, M, c, 1, loss, epochs=ep)
        cols = np.column_stack([base, base + 1, base + 2, base + 3, base + 4, base + 5, base + L.i_drift])
        kind = FactorKind("pseudorange rate", cols, 1, loss, evaluator=eval_pseudorange_rate, epochs=ep,
                     data=dict(sv_pos=sv_pos, sv_vel=sv_vel, z=z, inv_sigma=inv_sigma, row=rows_i))
        return self._add(kind)

    def _between(self, name, k, idx, A_prev, W, *, loss=None, c=None):
        """Linear between-factors r = W (x_{k+1}[idx] - A_prev x_k[idx] - c), one per k in `k`.

        A_prev (F, q, q), W (F, q, q) whiteners (W^T W = Q^{-1}), c (F, q) or None."""
        q = idx.size
        F = k.size
        M = np.concatenate([-np.einsum("fij,fjk->fik", W, A_prev), W], axis=2)
        cols = np.concatenate([k[:, None] * self.nx + idx, (k[:, None] + 1) * self.nx + idx], axis=1)
        cc = np.zeros((F, q)) if c is None else np.einsum("fij,fj->fi", W, c)
        return self.add_linear(name, cols, M, cc, q, loss, epochs=k)

    def add_constant_velocity(self, t_s, accel_psd_ecef, *, loss=None, epochs=None, Q=None, offsets=None,
                              name: str = "constant velocity") -> FactorKind:
        """Constant-velocity motion factors between consecutive epochs k, k+1.

        [p; v]_{k+1} = F [p; v]_k + w,  F = [[I, dt I], [0, I]],  w ~ N(0, Q(dt)) with Q of white
        acceleration of PSD accel_psd_ecef [m^2/s^3] (scalar, (3,) or (3, 3); process.white_acceleration_q).
        epochs: the k of each factor (default all 0..N-2). Q (6, 6): a fixed covariance instead of
        the PSD model (e.g. a diagonal one, whose factors touch at most three state blocks).
        offsets (N-1, 6): known increments c_k, [p; v]_{k+1} = F [p; v]_k + c_k + w (the IMU factor)."""

        if not self.layout.velocity:
            raise FgoError("constant-velocity factors need velocity in the state")
        t = as_array("t_s", t_s, shape=(self.N,))
        k = np.arange(self.N - 1) if epochs is None else self._epochs("constant velocity", epochs)
        k = k[k < self.N - 1]
        c = None if offsets is None else as_array("offsets", offsets, shape=(self.N - 1, 6))[k]
        dt = t[k + 1] - t[k]
        if np.any(dt <= 0):
            raise ValueError(f"t_s must increase: dt = {dt[dt <= 0][0]} at epoch {k[dt <= 0][0]}")
        S = np.asarray(accel_psd_ecef, dtype=float)
        S3 = S if S.ndim == 2 else np.diag(np.broadcast_to(S, (3,)))
        Qfix = None if Q is None else as_array("Q", Q, shape=(6, 6))
        Ws, As = process_whiteners(dt, lambda d: (white_acceleration_q(d, S3) if Qfix is None else Qfix, np.block(
            [[np.eye(3), d * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])), "constant velocity",
            key=((S3 if Qfix is None else Qfix).tobytes(), Qfix is None))  # exact values: no stale hit
        return self._between(name, k, self.layout.indices("posvel"), As, Ws, loss=loss, c=c)

    def add_imu(self, t_s, dp_ecef_m, dv_ecef_mps, accel_psd_ecef, *, loss=None) -> FactorKind:
        """IMU between-factors from mechanized increments (GNSS/INS), between every k, k+1:

            p_{k+1} = p_k + dt v_k + dp_k + w_p,   v_{k+1} = v_k + dv_k + w_v

        dp_k, dv_k (N-1, 3) [m, m/s]: what the strapdown INS integrates from k to k+1 starting at
        p = v = 0 (imu_increments); w ~ N(0, white_acceleration_q(dt, S)) with S = accel_psd_ecef
        [m^2/s^3], the PSD of the increments' errors (accelerometer noise plus what attitude and
        bias errors add). The constant-velocity factor is the same with dp = dv = 0."""
        dp = as_array("dp_ecef_m", dp_ecef_m, shape=(self.N - 1, 3))
        dv = as_array("dv_ecef_mps", dv_ecef_mps, shape=(self.N - 1, 3))
        return self.add_constant_velocity(t_s, accel_psd_ecef, loss=loss, offsets=np.hstack([dp, dv]), name="IMU")

    def add_clock(self, t_s, clock_bias_psd_m2ps: float, clock_drift_psd_m2ps3: float, *, isb_psd_m2ps: float = 0.0,
                  break_bias_after=None, Q=None) -> list:
        """Clock factors between k, k+1: b_{k+1} = b_k + dt d_k + w_b, d_{k+1} = d_k + w_d.

        The clock-drift random walk of process.clock_q (one oscillator: the drift is common to all
        constellations). break_bias_after: epochs k after which the receiver clock jumped (whole
        milliseconds on real receivers): there only the drift random walk is kept.
        Q (ns+1, ns+1): a fixed covariance of [w_b..., w_d] instead of the PSD model."""
        L = self.layout
        t = as_array("t_s", t_s, shape=(self.N,))
        k = np.arange(self.N - 1)
        brk = np.zeros(k.size, bool)
        if break_bias_after is not None:
            brk[self._epochs("break_bias_after", break_bias_after)[
                np.asarray(break_bias_after) < self.N - 1]] = True
        dt = t[k + 1] - t[k]
        if np.any(dt <= 0):
            raise ValueError(f"t_s must increase: dt = {dt[dt <= 0][0]} at epoch {k[dt <= 0][0]}")
        ns = L.n_sys
        out = []
        if not L.drift:  # bias random walk only
            Ws, As = process_whiteners(dt, lambda d: (clock_q(d, clock_bias_psd_m2ps, 0.0, ns, isb_psd_m2ps)[:ns, :ns],
                                                 np.eye(ns)), "clock", key=(clock_bias_psd_m2ps, isb_psd_m2ps, ns))
            keep = ~brk
            out.append(self._between("clock", k[keep], L.indices("bias"), As[keep], Ws[keep]))
            return out

        Qfix = None if Q is None else as_array("Q", Q, shape=(ns + 1, ns + 1))

        def make(d):
            A = np.eye(ns + 1)
            A[:ns, ns] = d
            return (clock_q(d, clock_bias_psd_m2ps, clock_drift_psd_m2ps3, ns, isb_psd_m2ps) if Qfix is None else Qfix), A

        Ws, As = process_whiteners(dt, make, "clock", key=(clock_bias_psd_m2ps, clock_drift_psd_m2ps3, isb_psd_m2ps, ns) + (
            () if Qfix is None else tuple(Qfix.ravel())))
        keep = ~brk
        out.append(self._between("clock", k[keep], L.indices("clock"), As[keep], Ws[keep]))
        if brk.any():
            Wd, Ad = process_whiteners(dt[brk], lambda d: (np.array([[clock_drift_psd_m2ps3 * d]]), np.eye(1)), "clock drift",
                                  key=(clock_drift_psd_m2ps3,))
            out.append(self._between("clock drift", k[brk], L.indices("drift"), Ad, Wd))
        return out

    def add_doppler_velocity(self, t_s, vel_ecef_mps, Sigma_vel, *, loss=None, epochs=None) -> FactorKind:
        """Doppler-velocity between-factors on positions (GraphGNSSLib): p_{k+1} - p_k = dt v_k + w.

        vel_ecef_mps (N, 3): velocity from the Doppler measurements of epoch k (gnss.velocity_ls);
        Sigma_vel: its covariance [m^2/s^2] (scalar sigma, (3,), (3, 3) or (N, 3, 3)); the factor's
        covariance is dt^2 Sigma_vel. Rows with NaN velocity must be left out via `epochs`."""
        t = as_array("t_s", t_s, shape=(self.N,))
        v = as_array("vel_ecef_mps", vel_ecef_mps, shape=(self.N, 3), finite=False)
        k = np.arange(self.N - 1) if epochs is None else self._epochs("Doppler velocity", epochs)
        k = k[k < self.N - 1]
        if not np.all(np.isfinite(v[k])):
            bad = k[~np.all(np.isfinite(v[k]), axis=1)][0]
            raise ValueError(f"Doppler velocity: vel_ecef_mps is NaN at epoch {bad} (leave such epochs out)")
        dt = t[k + 1] - t[k]
        S = np.asarray(Sigma_vel, dtype=float)
        if S.ndim == 3:
            S = S[k]
        W = whiteners(S, k.size, 3, "Doppler velocity") / dt[:, None, None]
        A = np.broadcast_to(np.eye(3), (k.size, 3, 3))
        return self._between("Doppler velocity", k, self.layout.indices("pos"), A, W, loss=loss,
                             c=dt[:, None] * v[k])

    def add_kind(self, name, cols, dim, evaluator, data, *, loss=None, epochs=None) -> FactorKind:
        """A nonlinear factor kind: evaluator(x, cols, data) -> (r (R,), vals (R, m)) on columns
        cols (R, m), with per-row arrays data {name: (R, ...)} (sliced with the rows)."""
        return self._add(FactorKind(name, cols, dim, loss, evaluator=evaluator, data=data, epochs=epochs))

    def without_kernels(self) -> "FactorGraph":
        """The same factors with every robust kernel removed (plain least squares)."""
        G = FactorGraph(self.N, self.layout)
        for k in self.kinds:
            G.add_factor_kind(k.subset(np.ones(k.n_factors, bool), loss=None))
        return G

    def window(self, first: int, last: int, *, touching_first_only: bool = False) -> "FactorGraph":
        """The graph of epochs first..last: every factor whose states all lie in that range
        (touching_first_only: only those that also touch epoch `first`, for marginalization)."""
        G = FactorGraph(last - first + 1, self.layout)
        lo, hi = first * self.nx, (last + 1) * self.nx
        for k in self.kinds:
            cmin, cmax = k.span
            mask = (cmin >= lo) & (cmax < hi)
            if touching_first_only:
                mask &= cmin < lo + self.nx
            if mask.any():
                G.add_factor_kind(k.subset(mask, lo, first))
        return G

    # ---- structure ------------------------------------------------------------------------------
    def finalize(self, check_connected: bool = True):
        """Fix the structure: residual count m, bandwidth u, the sparse pattern and each kind's
        KindPlan. Called by every evaluation; check_connected=False skips the test that every
        state is reached by some factor (the two-epoch graphs of marginalization)."""
        if self._ready:
            return
        if not self.kinds:
            raise FgoError("the factor graph is empty: add factors (pseudorange, prior, ...) before solving")
        touched = np.zeros(self.n, bool)
        for k in self.kinds:
            touched[k.cols.ravel()] = True
        if check_connected and not touched.all():
            j = int(np.argmax(~touched))
            raise FgoError(f"state '{self.layout.names[j % self.nx]}' of epoch {j // self.nx} is not connected "
                           "to any factor (no measurement and no motion/clock factor reaches it)")
        self.m = sum(k.n_rows for k in self.kinds)
        self.u = int(max(int((k.cols[:, -1] - k.cols[:, 0]).max()) for k in self.kinds))
        nb = (self.u + 1) * self.n
        indptr, off = [np.zeros(1, np.int64)], 0
        for k in self.kinds:
            m = k.cols.shape[1]
            indptr.append(off + m * np.arange(1, k.n_rows + 1, dtype=np.int64))
            off += m * k.n_rows
        self._plans = [KindPlan(k, self.u, self.n) for k in self.kinds]
        self._indptr = np.concatenate(indptr)
        self._indices = np.concatenate([k.cols.ravel() for k in self.kinds])
        self._rows_of_nz = np.repeat(np.arange(self.m), np.diff(self._indptr))
        # J^T J of unweighted linear kinds is constant: accumulate it once
        self._ab_const = np.zeros(nb)
        for k, plan in zip(self.kinds, self._plans):
            if plan.constant:
                self._ab_const += plan.band_values(k.M, nb)
        self._ready = True
        self._cache_x = None
        self._ab_for = None

    _finalize = finalize

    @property
    def m_rows(self) -> int:
        self.finalize()
        return self.m

    def _eval(self, x):
        """Per kind (r, vals), cached for the last x (optim asks for r and J at the same x)."""
        if self._cache_x is not None and np.array_equal(self._cache_x, x):
            return self._cache
        self._cache = [k.evaluate(x) for k in self.kinds]
        self._cache_x = np.array(x, copy=True)
        self._last_J = None
        return self._cache

    def residual(self, x) -> np.ndarray:
        """Whitened (and IRLS-weighted) residual vector r(x) of all factors (m,)."""
        self.finalize()
        out = []
        for sw, (r, _) in zip(self._sqrt_w, self._eval(x)):
            out.append(r if sw is None else r * sw)
        return np.concatenate(out)

    def jacobian(self, x):
        """Sparse Jacobian J = dr/dx (CSR, m x n), rows in the order of residual()."""
        self.finalize()
        ev = self._eval(x)
        if self._last_J is not None:  # same x, same weights: the same J (its J^T J stays cached)
            return self._last_J
        vals = []
        for sw, (_, v) in zip(self._sqrt_w, ev):
            vals.append(v if sw is None else v * sw[:, None])
        data = np.concatenate([v.ravel() for v in vals])
        if self.m * self.n <= DENSE_MAX:  # small graphs (sliding windows): dense J is cheaper to build
            J = np.zeros((self.m, self.n))
            J[self._rows_of_nz, self._indices] = data
        else:
            J = sp.csr_matrix((data, self._indices, self._indptr), shape=(self.m, self.n))
        self._last_J, self._last_vals = J, vals
        return J

    def _normal_banded(self, J) -> np.ndarray:
        """J^T J in LAPACK upper banded storage ab[u + i - j, j] = (J^T J)[i, j], shape (u+1, n)."""
        nb = (self.u + 1) * self.n
        if J is self._last_J:
            var = [(p.band, p.products(v).ravel()) for p, v in zip(self._plans, self._last_vals) if not p.constant]
            if not var:
                return self._ab_const.copy().reshape(self.u + 1, self.n)
            ab = np.bincount(np.concatenate([b for b, _ in var]), np.concatenate([p for _, p in var]), minlength=nb)
            ab += self._ab_const
            return ab.reshape(self.u + 1, self.n)
        A = sp.coo_matrix(J.T @ J)  # any other J of this graph's pattern
        keep = A.col >= A.row
        ab = np.zeros((self.u + 1, self.n))
        ab[self.u + A.row[keep] - A.col[keep], A.col[keep]] = A.data[keep]
        return ab

    def linear_solver(self, J, r, mu, d) -> np.ndarray:
        """Solve (J^T J + mu diag(d)) dx = -J^T r by banded Cholesky (scipy.linalg.solveh_banded).

        The argument order is that of course_lib.optim's `linear_solver`. J^T J is cached for the
        J last returned by jacobian(), so rejected LM trials reuse it."""
        if self._ab_for is not J:
            self._ab, self._ab_for = self._normal_banded(J), J
        ab = self._ab
        diag = ab[self.u].copy()
        if mu:
            ab[self.u] += mu * np.asarray(d, dtype=float)
        g = J.T @ r
        try:  # solveh_banded copies ab (overwrite_ab=False): the cached J^T J stays intact
            return sla.solveh_banded(ab, -g, lower=False, overwrite_ab=False, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise np.linalg.LinAlgError(self.explain_singular(exc)) from None
        finally:
            ab[self.u] = diag

    def explain_singular(self, exc) -> str:
        m = re.search(r"(\d+)", str(exc))
        if not m:
            return f"J^T J is not positive definite ({exc})"
        j = int(m.group(1)) - 1
        return (f"J^T J is not positive definite at state '{self.layout.names[j % self.nx]}' of epoch "
                f"{j // self.nx}: that state is not observable from its factors (too few satellites "
                "and no motion / clock factor, or a clock bias of a constellation never seen)")

    def information_banded(self, x) -> np.ndarray:
        """J^T J at x (with the current IRLS weights) in upper banded storage (u+1, n)."""
        J = self.jacobian(np.asarray(x, float).ravel())
        if self._ab_for is not J:
            self._ab, self._ab_for = self._normal_banded(J), J
        return self._ab.copy()

    def marginal_covariance(self, x, epoch: int = -1) -> np.ndarray:
        """Covariance (nx, nx) of one epoch's state (default: the newest), the block of (J^T J)^{-1}.

        Solves (J^T J) Y = E_k for the nx unit columns of epoch k with the banded Cholesky factor."""
        self.finalize()
        k = int(epoch) % self.N
        ab = self.information_banded(x)
        try:
            cb = sla.cholesky_banded(ab, lower=False, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise FgoError(self.explain_singular(exc)) from None
        E = np.zeros((self.n, self.nx))
        E[k * self.nx + np.arange(self.nx), np.arange(self.nx)] = 1.0
        Y = sla.cho_solve_banded((cb, False), E, check_finite=False)
        block = Y[k * self.nx:(k + 1) * self.nx]
        return 0.5 * (block + block.T)

    # ---- costs and weights ------------------------------------------------------------------------
    def cost(self, x) -> float:
        """The robust cost e(x) = sum_f rho(||r_f(x)||) (1/2 ||r||^2 without kernels)."""
        self.finalize()
        return float(sum(k.factor_costs(r).sum() for k, (r, _) in zip(self.kinds, self._eval(x))))

    def cost_by_kind(self, x) -> dict:
        self.finalize()
        return {k.name: float(k.factor_costs(r).sum()) for k, (r, _) in zip(self.kinds, self._eval(x))}

    @property
    def robust(self) -> bool:
        return any(k.loss is not None for k in self.kinds)

    def update_weights(self, x) -> dict:
        """IRLS: w_f = psi(u_f)/u_f at the current x for every factor with a kernel; returns them."""
        self.finalize()
        out = {}
        for i, (k, (r, _)) in enumerate(zip(self.kinds, self._eval(x))):
            if k.loss is None:
                continue
            w = k.weights(r)
            self._sqrt_w[i] = np.repeat(np.sqrt(w), k.dim) if k.dim > 1 else np.sqrt(w)
            out[k.name] = w
        self._ab_for = self._last_J = None
        return out

    def weights_at(self, x) -> dict:
        """{kind name: IRLS weight of each factor} at x for every kind with a kernel (no state change)."""
        self.finalize()
        return {k.name: k.weights(r) for k, (r, _) in zip(self.kinds, self._eval(x)) if k.loss is not None}

    def gradient(self, x) -> np.ndarray:
        """Gradient of the robust cost e(x) = sum rho(||r_f||): J^T W r with the weights w = psi(u)/u at x
        (J^T r without kernels). Zero at a stationary point; what `converged` is judged by."""
        self.finalize()
        x = np.asarray(x, float).ravel()
        parts, rows = [], []
        for k, (r, v) in zip(self.kinds, self._eval(x)):
            w = k.weights(r)
            wr = r * (np.repeat(w, k.dim) if k.dim > 1 else w)
            parts.append((v * wr[:, None]).ravel())
        data = np.concatenate(parts)
        return np.bincount(self._indices, data, minlength=self.n)

    def reset_weights(self):
        self._sqrt_w = [None] * len(self.kinds)
        self._ab_for = self._last_J = None

    # ---- patterns for plotting ---------------------------------------------------------------
    def jacobian_pattern(self) -> sp.csr_matrix:
        """Sparsity pattern of J (m x n, boolean CSR): which state each residual row touches."""
        self.finalize()
        data = np.ones(self._indices.size, bool)
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(self.m, self.n))

    def hessian_pattern(self) -> sp.csr_matrix:
        """Sparsity pattern of J^T J (n x n, boolean)."""
        P = self.jacobian_pattern().astype(np.int8)
        return (P.T @ P).astype(bool).tocsr()

    def summary(self) -> dict:
        """{kind: number of factors}, plus the numbers of states, unknowns and residuals."""
        self.finalize()
        out = {k.name: k.n_factors for k in self.kinds}
        out.update(epochs=self.N, unknowns=self.n, residuals=self.m, bandwidth=self.u)
        return out
