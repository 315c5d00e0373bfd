"""Factor graph optimization for GNSS (and GNSS/INS) positioning (floor 2, estimators).

Derived in notebooks/12_factor_graphs.ipynb; compared with the EKF in notebooks/13_ekf_vs_fgo.ipynb.

MAP estimation of all states X = (x_0 .. x_{N-1}) given all measurements is a product of factors,

    p(X | Z) ~ prod_i f_i(X_i),   f_i = exp(-1/2 ||r_i(X_i)||^2)   (Gaussian factor, whitened r_i)

so the MAP estimate minimises the lecture's cost

    e(X) = sum_i rho(||r_i(X_i)||),    r_i = Sigma_i^{-1/2} (h_i(X_i) - z_i)

(rho(u) = u^2/2 for Gaussian factors, a robust loss of course_lib.robust otherwise). Every factor
touches one or two consecutive epochs, so with the states ordered epoch by epoch the Jacobian J
is block-sparse and J^T J is block-banded (bandwidth about two state blocks): the linear step of
Gauss-Newton / Levenberg-Marquardt is a banded Cholesky, O(N) in the number of epochs.

State of one epoch (contract order): [x, y, z (ECEF m), vx, vy, vz (m/s), b_sys... (m), d (m/s)]
(velocity and drift optional, see StateLayout). Factors, each vectorized over all factors of one
kind (one numpy evaluation per kind, never one Python call per factor):

    prior             r = R (x_k[idx] - m)                       R^T R = Sigma^{-1}
    pseudorange       r = (||p_sat - p_k|| + sagnac + b_s,k - rho) / sigma_rho      (gnss.pseudorange)
    pseudorange rate  r = (rho_dot(p_k, v_k, d_k) - rho_dot_meas) / sigma           (gnss.pseudorange_rate)
    constant velocity r = W ([p; v]_{k+1} - F [p; v]_k),  F = [[I, dt I], [0, I]], W^T W = Q^{-1}
    clock             r = W ([b; d]_{k+1} - F_c [b; d]_k)   (clock-drift random walk, kalman.clock_q)
    Doppler velocity  r = W_v (p_{k+1} - p_k - dt v_dop,k)      (between-factor as in GraphGNSSLib)
    IMU               r = W (x_{k+1} - f_INS(x_k, imu))         (mechanized increments, GNSS/INS)

The solver is course_lib.optim.levenberg_marquardt (or gauss_newton) with the banded linear solve
of FactorGraph.linear_solver plugged in. Robust kernels: iteratively reweighted least squares,
the weights w = rho'(u)/u fixed during one GN/LM step and recomputed at the new estimate (as
GTSAM's robust noise models do), so the step solves a weighted least-squares problem whose
fixed point is a stationary point of the robust cost.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from . import gnss, optim, robust
from ._validate import as_array, positive

__all__ = [
    "StateLayout", "FactorGraph", "FgoError", "FgoResult", "solve", "GnssFgoConfig", "build_gnss_graph",
    "initial_states", "solve_gnss", "sliding_window", "SlidingWindowResult",
]


class FgoError(ValueError):
    """A factor graph that cannot be solved as posed (empty, unconnected, unobservable state)."""


# ---- states ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class StateLayout:
    """Layout of one epoch's state block: [p (3), v (3)?, b_1..b_ns, d?, extra...].

    n_sys: number of clock biases (one per constellation present, contract 1; 0 for a graph of
    position fixes, which has no clock); velocity / drift:
    whether v (m/s) and the clock drift d (m/s) are states; extra: names of further states appended
    after the clock (the GNSS/INS filter adds attitude and IMU biases).
    """

    n_sys: int = 1
    velocity: bool = True
    drift: bool = True
    extra: tuple = ()
    systems: tuple = (gnss.GPS,)

    def __post_init__(self):
        if int(self.n_sys) < 0:
            raise ValueError(f"n_sys (number of clock biases) must be 0 or more, got {self.n_sys!r}")
        if len(self.systems) != self.n_sys:
            object.__setattr__(self, "systems", tuple(range(self.n_sys)))

    @property
    def system_names(self) -> tuple:
        return tuple(gnss.SYSTEM_NAMES.get(int(s), str(int(s))) for s in self.systems)

    @property
    def pos(self) -> slice:
        return slice(0, 3)

    @property
    def vel(self) -> slice:
        if not self.velocity:
            raise FgoError("this state layout has no velocity")
        return slice(3, 6)

    @property
    def bias(self) -> slice:
        o = 6 if self.velocity else 3
        return slice(o, o + self.n_sys)

    @property
    def i_drift(self) -> int:
        if not self.drift:
            raise FgoError("this state layout has no clock drift")
        return self.bias.stop

    @property
    def i_extra(self) -> int:
        return self.bias.stop + (1 if self.drift else 0)

    @property
    def nx(self) -> int:
        return self.i_extra + len(self.extra)

    @property
    def names(self) -> list:
        out = ["x", "y", "z"] + (["vx", "vy", "vz"] if self.velocity else [])
        out += [f"b_{self.system_names[s] if s < len(self.system_names) else s}" for s in range(self.n_sys)]
        out += (["d"] if self.drift else []) + list(self.extra)
        return out

    def indices(self, components) -> np.ndarray:
        """State offsets of 'pos', 'vel', 'clock' (biases + drift), 'bias', 'drift', 'all', or a list."""
        if isinstance(components, str):
            c = components.lower()
            table = {"pos": range(0, 3), "all": range(self.nx), "bias": range(self.bias.start, self.bias.stop)}
            if self.velocity:
                table["vel"] = range(3, 6)
                table["posvel"] = range(0, 6)
            if self.drift:
                table["drift"] = [self.i_drift]
            table["clock"] = list(table["bias"]) + ([self.i_drift] if self.drift else [])
            if c not in table:
                raise ValueError(f"unknown state components {components!r}; choose one of {sorted(table)}")
            return np.asarray(list(table[c]), dtype=np.int64)
        idx = np.asarray(components, dtype=np.int64).ravel()
        if idx.size == 0 or idx.min() < 0 or idx.max() >= self.nx or np.unique(idx).size != idx.size:
            raise ValueError(f"state components must be distinct offsets in [0, {self.nx}), got {components!r}")
        return idx

    @classmethod
    def for_measurements(cls, meas: gnss.GnssMeasurements, *, velocity: bool = True, drift: bool = True,
                         extra: tuple = ()) -> "StateLayout":
        systems = tuple(int(s) for s in meas.systems) or (gnss.GPS,)
        return cls(n_sys=len(systems), velocity=velocity, drift=drift, extra=tuple(extra), systems=systems)


# ---- one kind of factor, vectorized ---------------------------------------------------------------

class _Kind:
    """All factors of one kind: R whitened residual rows, each touching m state columns.

    cols (R, m) global columns (ascending in each row); dim rows per factor (a robust kernel acts
    on the norm of one factor's rows); linear kinds: r = sum(M * x[cols], 1) - c with constant M;
    nonlinear kinds: evaluator(x, cols, data) -> (r (R,), vals (R, m)) with per-row arrays `data`.
    epochs (F,): the (first) epoch of each factor. `subset` slices factors for sliding windows.
    """

    def __init__(self, name: str, cols, dim: int, loss=None, *, M=None, c=None, evaluator=None,
                 data=None, epochs=None):
        self.name = name
        self.cols = np.ascontiguousarray(cols, dtype=np.int64)
        self.dim = int(dim)
        self.loss = None if loss is None else robust.get(loss)
        if isinstance(self.loss, robust.L2):
            self.loss = None
        self.M = None if M is None else np.ascontiguousarray(M, dtype=float)
        self.c = None if c is None else np.ascontiguousarray(c, dtype=float)
        self.evaluator = evaluator
        self.data = data or {}
        R = self.cols.shape[0]
        if R % self.dim:
            raise ValueError(f"{name}: {R} rows is not a multiple of the factor dimension {dim}")
        self.epochs = (np.zeros(R // self.dim, np.int64) if epochs is None
                       else np.asarray(epochs, dtype=np.int64))
        self.sqrt_w = None  # IRLS: sqrt of the weight of each row (None: all ones)
        if R and np.any(np.diff(self.cols, axis=1) <= 0):
            raise AssertionError(f"{name}: columns must be strictly ascending in every row")

    def subset(self, factor_mask, col_shift: int, epoch_shift: int) -> "_Kind":
        """The factors where factor_mask is True, with columns and epochs shifted (a window)."""
        rows = np.repeat(factor_mask, self.dim)
        k = _Kind(self.name, self.cols[rows] - col_shift, self.dim, self.loss,
                  M=None if self.M is None else self.M[rows], c=None if self.c is None else self.c[rows],
                  evaluator=self.evaluator, data={n: v[rows] for n, v in self.data.items()},
                  epochs=self.epochs[factor_mask] - epoch_shift)
        return k

    @property
    def linear(self) -> bool:
        return self.M is not None

    @property
    def n_rows(self) -> int:
        return int(self.cols.shape[0])

    @property
    def n_factors(self) -> int:
        return self.n_rows // self.dim

    def evaluate(self, x: np.ndarray):
        """Unweighted whitened residual (R,) and Jacobian values (R, m)."""
        if self.linear:
            return np.einsum("rm,rm->r", self.M, x[self.cols]) - self.c, self.M
        return self.evaluator(x, self.cols, self.data)

    def _products(self, vals: np.ndarray) -> np.ndarray:
        """Upper-triangle entries of sum_rows v v^T over each group of rows with equal columns (G, P).

        Rows are scattered into zero-padded groups (G, s_max, m) so that one batched matmul
        V^T V does the sums (much faster than scattering every row's outer product)."""
        G, smax, m = self._starts.size, self._smax, vals.shape[1]
        if smax == 1:
            V = vals.reshape(G, 1, m)
        else:
            V = np.zeros((G * smax, m))
            V[self._slot] = vals
            V = V.reshape(G, smax, m)
        return np.matmul(V.transpose(0, 2, 1), V)[:, self._pa, self._pb]

    def factor_norms(self, r: np.ndarray) -> np.ndarray:
        if self.dim == 1:
            return np.abs(r)
        return np.sqrt(np.einsum("fd,fd->f", r.reshape(-1, self.dim), r.reshape(-1, self.dim)))

    def factor_costs(self, r: np.ndarray) -> np.ndarray:
        u = self.factor_norms(r)
        return 0.5 * u * u if self.loss is None else self.loss.rho(u)

    def weights(self, r: np.ndarray) -> np.ndarray:
        """IRLS weight of each factor, w = psi(u)/u at u = ||r_factor|| (1 without a kernel)."""
        if self.loss is None:
            return np.ones(self.n_factors)
        return self.loss.weight(self.factor_norms(r))


def _whitener(Sigma, q: int, name: str) -> np.ndarray:
    """W (q, q) with W^T W = Sigma^{-1}, from a scalar sigma, (q,) sigmas or a (q, q) covariance."""
    S = np.asarray(Sigma, dtype=float)
    if S.ndim == 0 or S.ndim == 1:
        s = np.broadcast_to(S, (q,)) if S.ndim == 0 else S
        if s.shape != (q,):
            raise ValueError(f"{name}: sigma must be a scalar or have length {q}, got shape {S.shape}")
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"{name}: sigma must be positive and finite, got {s}")
        return np.diag(1.0 / s)
    if S.shape != (q, q):
        raise ValueError(f"{name}: covariance must be ({q}, {q}), got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise ValueError(f"{name}: covariance contains NaN or inf")
    try:
        L = np.linalg.cholesky(0.5 * (S + S.T))
    except np.linalg.LinAlgError:
        raise ValueError(f"{name}: covariance must be positive definite (smallest eigenvalue "
                         f"{np.linalg.eigvalsh(0.5 * (S + S.T)).min():.3g})") from None
    return np.linalg.inv(L)  # lower triangular; inv is fastest for these small blocks


def _whiteners(Sigma, F: int, q: int, name: str) -> np.ndarray:
    """(F, q, q) whiteners from one Sigma for all factors or a stack (F, q, q) of covariances."""
    S = np.asarray(Sigma, dtype=float)
    if S.ndim == 3:
        if S.shape != (F, q, q):
            raise ValueError(f"{name}: expected covariances of shape ({F}, {q}, {q}), got {S.shape}")
        if not np.all(np.isfinite(S)):
            raise ValueError(f"{name}: covariance contains NaN or inf")
        try:
            L = np.linalg.cholesky(0.5 * (S + np.swapaxes(S, 1, 2)))
        except np.linalg.LinAlgError:
            bad = [f for f in range(F) if np.linalg.eigvalsh(S[f]).min() <= 0][:1]
            raise ValueError(f"{name}: covariance must be positive definite (not at factor {bad[0] if bad else '?'})") from None
        return np.linalg.inv(L)
    W = _whitener(S, q, name)
    return np.broadcast_to(W, (F, q, q))


_PROCESS_CACHE: dict = {}
_TRIU: dict = {}


def _triu(m: int):
    if m not in _TRIU:
        _TRIU[m] = np.triu_indices(m)
    return _TRIU[m]
_DENSE_MAX = 400_000
"""Graphs with m * n at most this get a dense Jacobian (sliding windows); larger ones CSR."""


def _eval_pseudorange(x, cols, data):
    """r = (gnss.pseudorange(p, b, p_sat) - rho) / sigma and its Jacobian rows on [p, b]."""
    rho, J_pos = gnss.pseudorange(x[cols[:, :3]], x[cols[:, 3]], data["sv_pos"])
    inv_sigma = data["inv_sigma"]
    vals = np.empty((rho.size, 4))
    vals[:, :3] = J_pos * inv_sigma[:, None]
    vals[:, 3] = inv_sigma
    return (rho - data["z"]) * inv_sigma, vals


def _eval_pseudorange_rate(x, cols, data):
    """r = (gnss.pseudorange_rate(p, v, d, p_sat, v_sat) - rho_dot) / sigma, Jacobian on [p, v, d]."""
    rate, J_pos, J_vel = gnss.pseudorange_rate(x[cols[:, :3]], x[cols[:, 3:6]], x[cols[:, 6]],
                                               data["sv_pos"], data["sv_vel"])
    inv_sigma = data["inv_sigma"]
    vals = np.empty((rate.size, 7))
    vals[:, :3] = J_pos * inv_sigma[:, None]
    vals[:, 3:6] = J_vel * inv_sigma[:, None]
    vals[:, 6] = inv_sigma
    return (rate - data["z"]) * inv_sigma, vals


# ---- the graph --------------------------------------------------------------------------------------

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
        self.kinds: list[_Kind] = []
        self._ready = False
        self._cache_x = None
        self._last_J = None

    # ---- adding factors ----------------------------------------------------------------------
    def _epochs(self, name, epochs) -> np.ndarray:
        e = np.atleast_1d(np.asarray(epochs, dtype=np.int64))
        if e.size and (e.min() < 0 or e.max() >= self.N):
            raise ValueError(f"{name}: epoch indices must lie in [0, {self.N}), got [{e.min()}, {e.max()}]")
        return e

    def _add(self, kind: _Kind) -> _Kind:
        if kind.n_rows:
            self.kinds.append(kind)
            self._ready = False
        return kind

    def add_linear(self, name: str, epochs_cols, M, c, dim: int, loss=None, epochs=None) -> _Kind:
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
        return self._add(_Kind(name, rows_cols, dim, loss, M=M.reshape(F * dim, m), c=c.ravel(),
                               epochs=epochs))

    def add_prior(self, epochs, components, mean, Sigma, *, loss=None, name: str = "prior") -> _Kind:
        """Prior (unary) factors r = W (x_k[idx] - mean_k) on the given epochs.

        components: 'pos', 'vel', 'clock', 'bias', 'drift', 'posvel', 'all' or offsets;
        mean (q,) or (F, q); Sigma: sigma scalar / (q,) sigmas / (q, q) or (F, q, q) covariance.
        A loosely coupled GNSS FGO is a prior on 'pos' at every epoch (position fixes)."""
        e = self._epochs(name, epochs)
        idx = self.layout.indices(components)
        q = idx.size
        mean = as_array(f"{name} mean", np.broadcast_to(np.asarray(mean, dtype=float), (e.size, q)) if
                        np.ndim(mean) <= 1 else mean, shape=(e.size, q), finite=False)
        W = _whiteners(Sigma, e.size, q, name)
        cols = e[:, None] * self.nx + idx[None, :]
        c = np.einsum("fij,fj->fi", W, mean)
        return self.add_linear(name, cols, W, c, q, loss, epochs=e)

    def add_position(self, epochs, pos_ecef_m, Sigma_m, *, loss=None) -> _Kind:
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

    def add_pseudorange(self, meas: gnss.GnssMeasurements, *, loss=None, rows=None) -> _Kind:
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
        kind = _Kind("pseudorange", cols, 1, loss, evaluator=_eval_pseudorange, epochs=ep,
                     data=dict(sv_pos=sv_pos, z=z, inv_sigma=inv_sigma, row=rows_i))
        return self._add(kind)

    def add_pseudorange_rate(self, meas: gnss.GnssMeasurements, *, loss=None, los_pos_ecef_m=None) -> _Kind:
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
        kind = _Kind("pseudorange rate", cols, 1, loss, evaluator=_eval_pseudorange_rate, epochs=ep,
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

    def add_constant_velocity(self, t_s, accel_psd_ecef, *, loss=None, epochs=None, Q=None, _c=None,
                              _name: str = "constant velocity") -> _Kind:
        """Constant-velocity motion factors between consecutive epochs k, k+1.

        [p; v]_{k+1} = F [p; v]_k + w,  F = [[I, dt I], [0, I]],  w ~ N(0, Q(dt)) with Q of white
        acceleration of PSD accel_psd_ecef [m^2/s^3] (scalar, (3,) or (3, 3); kalman.white_acceleration_q).
        epochs: the k of each factor (default all 0..N-2). Q (6, 6): a fixed covariance instead of
        the PSD model (e.g. a diagonal one, whose factors touch at most three state blocks)."""
        from .kalman import white_acceleration_q

        if not self.layout.velocity:
            raise FgoError("constant-velocity factors need velocity in the state")
        t = as_array("t_s", t_s, shape=(self.N,))
        k = np.arange(self.N - 1) if epochs is None else self._epochs("constant velocity", epochs)
        k = k[k < self.N - 1]
        name, c = _name, (None if _c is None else _c[k])
        dt = t[k + 1] - t[k]
        if np.any(dt <= 0):
            raise ValueError(f"t_s must increase: dt = {dt[dt <= 0][0]} at epoch {k[dt <= 0][0]}")
        S = np.asarray(accel_psd_ecef, dtype=float)
        S3 = S if S.ndim == 2 else np.diag(np.broadcast_to(S, (3,)))
        Qfix = None if Q is None else as_array("Q", Q, shape=(6, 6))
        Ws, As = self._per_dt(dt, lambda d: (white_acceleration_q(d, S3) if Qfix is None else Qfix, np.block(
            [[np.eye(3), d * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])), "constant velocity",
            key=tuple(np.round(S3 if Qfix is None else Qfix, 12).ravel()) + (Qfix is None,))
        return self._between(name, k, self.layout.indices("posvel"), As, Ws, loss=loss, c=c)

    def add_imu(self, t_s, dp_ecef_m, dv_ecef_mps, accel_psd_ecef, *, loss=None) -> _Kind:
        """IMU between-factors from mechanized increments (GNSS/INS), between every k, k+1:

            p_{k+1} = p_k + dt v_k + dp_k + w_p,   v_{k+1} = v_k + dv_k + w_v

        dp_k, dv_k (N-1, 3) [m, m/s]: what the strapdown INS integrates from k to k+1 starting at
        p = v = 0 (imu_increments); w ~ N(0, white_acceleration_q(dt, S)) with S = accel_psd_ecef
        [m^2/s^3], the PSD of the increments' errors (accelerometer noise plus what attitude and
        bias errors add). The constant-velocity factor is the same with dp = dv = 0."""
        dp = as_array("dp_ecef_m", dp_ecef_m, shape=(self.N - 1, 3))
        dv = as_array("dv_ecef_mps", dv_ecef_mps, shape=(self.N - 1, 3))
        return self.add_constant_velocity(t_s, accel_psd_ecef, loss=loss, _c=np.hstack([dp, dv]), _name="IMU")

    @staticmethod
    def _per_dt(dt, make, name, key=()):
        """make(dt) -> (Q, A) once per distinct dt (dt is usually constant): whiteners W (F, q, q), A.

        Results are memoized on (name, key, dt): a sliding window rebuilds the same factors often."""
        ud, inv = np.unique(np.round(dt, 9), return_inverse=True)
        if ud.size == 0:
            return np.zeros((0, 1, 1)), np.zeros((0, 1, 1))
        Ws, As = [], []
        for d in ud:
            ck = (name, key, float(d))
            if ck not in _PROCESS_CACHE:
                Q, A = make(float(d))
                try:
                    W = _whitener(Q, Q.shape[0], name)
                except ValueError as exc:
                    raise ValueError(f"{exc}: the process noise Q must be positive definite (all PSDs > 0)") from None
                if len(_PROCESS_CACHE) > 4096:
                    _PROCESS_CACHE.clear()
                _PROCESS_CACHE[ck] = (W, A)
            Ws.append(_PROCESS_CACHE[ck][0])
            As.append(_PROCESS_CACHE[ck][1])
        return np.stack(Ws)[inv], np.stack(As)[inv]

    def add_clock(self, t_s, bias_psd_m2ps: float, drift_psd_m2ps3: float, *, isb_psd_m2ps: float = 0.0,
                  break_bias_after=None, Q=None) -> list:
        """Clock factors between k, k+1: b_{k+1} = b_k + dt d_k + w_b, d_{k+1} = d_k + w_d.

        The clock-drift random walk of kalman.clock_q (one oscillator: the drift is common to all
        constellations). break_bias_after: epochs k after which the receiver clock jumped (whole
        milliseconds on real receivers): there only the drift random walk is kept.
        Q (ns+1, ns+1): a fixed covariance of [w_b..., w_d] instead of the PSD model."""
        from .kalman import clock_q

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
            Ws, As = self._per_dt(dt, lambda d: (clock_q(d, bias_psd_m2ps, 0.0, ns, isb_psd_m2ps)[:ns, :ns],
                                                 np.eye(ns)), "clock", key=(bias_psd_m2ps, isb_psd_m2ps, ns))
            keep = ~brk
            out.append(self._between("clock", k[keep], L.indices("bias"), As[keep], Ws[keep]))
            return out

        Qfix = None if Q is None else as_array("Q", Q, shape=(ns + 1, ns + 1))

        def make(d):
            A = np.eye(ns + 1)
            A[:ns, ns] = d
            return (clock_q(d, bias_psd_m2ps, drift_psd_m2ps3, ns, isb_psd_m2ps) if Qfix is None else Qfix), A

        Ws, As = self._per_dt(dt, make, "clock", key=(bias_psd_m2ps, drift_psd_m2ps3, isb_psd_m2ps, ns) + (
            () if Qfix is None else tuple(Qfix.ravel())))
        keep = ~brk
        out.append(self._between("clock", k[keep], L.indices("clock"), As[keep], Ws[keep]))
        if brk.any():
            Wd, Ad = self._per_dt(dt[brk], lambda d: (np.array([[drift_psd_m2ps3 * d]]), np.eye(1)), "clock drift",
                                  key=(drift_psd_m2ps3,))
            out.append(self._between("clock drift", k[brk], L.indices("drift"), Ad, Wd))
        return out

    def add_doppler_velocity(self, t_s, vel_ecef_mps, Sigma_vel, *, loss=None, epochs=None) -> _Kind:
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
        W = _whiteners(S, k.size, 3, "Doppler velocity") / dt[:, None, None]
        A = np.broadcast_to(np.eye(3), (k.size, 3, 3))
        return self._between("Doppler velocity", k, self.layout.indices("pos"), A, W, loss=loss,
                             c=dt[:, None] * v[k])

    def add_kind(self, name, cols, dim, evaluator, data, *, loss=None, epochs=None) -> _Kind:
        """A nonlinear factor kind: evaluator(x, cols, data) -> (r (R,), vals (R, m)) on columns
        cols (R, m), with per-row arrays data {name: (R, ...)} (sliced with the rows)."""
        return self._add(_Kind(name, cols, dim, loss, evaluator=evaluator, data=data, epochs=epochs))

    def without_kernels(self) -> "FactorGraph":
        """The same factors with every robust kernel removed (plain least squares)."""
        G = FactorGraph(self.N, self.layout)
        for k in self.kinds:
            c = k.subset(np.ones(k.n_factors, bool), 0, 0)
            c.loss = None
            G._add(c)
        return G

    def window(self, first: int, last: int, *, touching_first_only: bool = False) -> "FactorGraph":
        """The graph of epochs first..last: every factor whose states all lie in that range
        (touching_first_only: only those that also touch epoch `first`, for marginalization)."""
        G = FactorGraph(last - first + 1, self.layout)
        lo, hi = first * self.nx, (last + 1) * self.nx
        for k in self.kinds:
            if getattr(k, "_span", None) is None:
                k._span = (k.cols[::k.dim, 0], k.cols[::k.dim, -1])
            cmin, cmax = k._span
            mask = (cmin >= lo) & (cmax < hi)
            if touching_first_only:
                mask &= cmin < lo + self.nx
            if mask.any():
                G._add(k.subset(mask, lo, first))
        return G

    # ---- structure ------------------------------------------------------------------------------
    def _finalize_loose(self):
        """Finalize without the connectivity check (marginalization graphs)."""
        self._finalize(check=False)

    def _finalize(self, check: bool = True):
        if self._ready:
            return
        if not self.kinds:
            raise FgoError("the factor graph is empty: add factors (pseudorange, prior, ...) before solving")
        touched = np.zeros(self.n, bool)
        for k in self.kinds:
            touched[k.cols.ravel()] = True
        if check and not touched.all():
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
            pa, pb = _triu(m)
            k._pa, k._pb = pa, pb
            # rows with the same columns (one epoch's satellites) are summed before scattering
            change = np.any(k.cols[1:] != k.cols[:-1], axis=1)
            k._starts = np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64)
            sizes = np.diff(np.append(k._starts, k.n_rows))
            k._smax = int(sizes.max())
            group = np.repeat(np.arange(k._starts.size), sizes)
            k._slot = group * k._smax + (np.arange(k.n_rows) - k._starts[group])
            cg = k.cols[k._starts]
            k._band = ((self.u + cg[:, pa] - cg[:, pb]) * self.n + cg[:, pb]).ravel()
        self._indptr = np.concatenate(indptr)
        self._indices = np.concatenate([k.cols.ravel() for k in self.kinds])
        self._rows_of_nz = np.repeat(np.arange(self.m), np.diff(self._indptr))
        # J^T J of unweighted linear kinds is constant: accumulate it once
        self._ab_const = np.zeros(nb)
        for k in self.kinds:
            k._const = k.linear and k.loss is None
            if k._const:
                self._ab_const += np.bincount(k._band, k._products(k.M).ravel(), minlength=nb)
                k._band = None
        self._ready = True
        self._cache_x = None

    @property
    def m_rows(self) -> int:
        self._finalize()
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
        self._finalize()
        out = []
        for k, (r, _) in zip(self.kinds, self._eval(x)):
            out.append(r if k.sqrt_w is None else r * k.sqrt_w)
        return np.concatenate(out)

    def jacobian(self, x):
        """Sparse Jacobian J = dr/dx (CSR, m x n), rows in the order of residual()."""
        self._finalize()
        ev = self._eval(x)
        if self._last_J is not None:  # same x, same weights: the same J (its J^T J stays cached)
            return self._last_J
        vals = []
        for k, (_, v) in zip(self.kinds, ev):
            vals.append(v if k.sqrt_w is None else v * k.sqrt_w[:, None])
        data = np.concatenate([v.ravel() for v in vals])
        if self.m * self.n <= _DENSE_MAX:  # small graphs (sliding windows): dense J is cheaper to build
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
            var = [(k._band, k._products(v).ravel()) for k, v in zip(self.kinds, self._last_vals) if not k._const]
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
        if getattr(self, "_ab_for", None) is not J:
            self._ab, self._ab_for = self._normal_banded(J), J
        ab = self._ab
        diag = ab[self.u].copy()
        if mu:
            ab[self.u] += mu * np.asarray(d, dtype=float)
        g = J.T @ r
        try:  # solveh_banded copies ab (overwrite_ab=False): the cached J^T J stays intact
            return sla.solveh_banded(ab, -g, lower=False, overwrite_ab=False, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise np.linalg.LinAlgError(self._explain_singular(exc)) from None
        finally:
            ab[self.u] = diag

    def _explain_singular(self, exc) -> str:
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
        if getattr(self, "_ab_for", None) is not J:
            self._ab, self._ab_for = self._normal_banded(J), J
        return self._ab.copy()

    def marginal_covariance(self, x, epoch: int = -1) -> np.ndarray:
        """Covariance (nx, nx) of one epoch's state (default: the newest), the block of (J^T J)^{-1}.

        Solves (J^T J) Y = E_k for the nx unit columns of epoch k with the banded Cholesky factor."""
        self._finalize()
        k = int(epoch) % self.N
        ab = self.information_banded(x)
        try:
            cb = sla.cholesky_banded(ab, lower=False, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise FgoError(self._explain_singular(exc)) from None
        E = np.zeros((self.n, self.nx))
        E[k * self.nx + np.arange(self.nx), np.arange(self.nx)] = 1.0
        Y = sla.cho_solve_banded((cb, False), E, check_finite=False)
        block = Y[k * self.nx:(k + 1) * self.nx]
        return 0.5 * (block + block.T)

    # ---- costs and weights ------------------------------------------------------------------------
    def cost(self, x) -> float:
        """The robust cost e(x) = sum_f rho(||r_f(x)||) (1/2 ||r||^2 without kernels)."""
        self._finalize()
        return float(sum(k.factor_costs(r).sum() for k, (r, _) in zip(self.kinds, self._eval(x))))

    def cost_by_kind(self, x) -> dict:
        self._finalize()
        return {k.name: float(k.factor_costs(r).sum()) for k, (r, _) in zip(self.kinds, self._eval(x))}

    @property
    def robust(self) -> bool:
        return any(k.loss is not None for k in self.kinds)

    def update_weights(self, x) -> dict:
        """IRLS: w_f = psi(u_f)/u_f at the current x for every factor with a kernel; returns them."""
        self._finalize()
        out = {}
        for k, (r, _) in zip(self.kinds, self._eval(x)):
            if k.loss is None:
                continue
            w = k.weights(r)
            k.sqrt_w = np.repeat(np.sqrt(w), k.dim) if k.dim > 1 else np.sqrt(w)
            out[k.name] = w
        self._ab_for = self._last_J = None
        return out

    def reset_weights(self):
        for k in self.kinds:
            k.sqrt_w = None
        self._ab_for = self._last_J = None

    # ---- patterns for plotting ---------------------------------------------------------------
    def jacobian_pattern(self) -> sp.csr_matrix:
        """Sparsity pattern of J (m x n, boolean CSR): which state each residual row touches."""
        self._finalize()
        data = np.ones(self._indices.size, bool)
        return sp.csr_matrix((data, self._indices, self._indptr), shape=(self.m, self.n))

    def hessian_pattern(self) -> sp.csr_matrix:
        """Sparsity pattern of J^T J (n x n, boolean)."""
        P = self.jacobian_pattern().astype(np.int8)
        return (P.T @ P).astype(bool).tocsr()

    def summary(self) -> dict:
        """{kind: number of factors}, plus the numbers of states, unknowns and residuals."""
        self._finalize()
        out = {k.name: k.n_factors for k in self.kinds}
        out.update(epochs=self.N, unknowns=self.n, residuals=self.m, bandwidth=self.u)
        return out


# ---- solving ----------------------------------------------------------------------------------------

class _States:
    """Named views of the state matrix x (N, nx) of a result (contract order)."""

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def vel_ecef_mps(self) -> np.ndarray:
        return self.x[:, self.layout.vel] if self.layout.velocity else np.full((self.x.shape[0], 3), np.nan)

    @property
    def clock_bias_m(self) -> np.ndarray:
        return self.x[:, self.layout.bias]

    @property
    def clock_drift_mps(self) -> np.ndarray:
        return self.x[:, self.layout.i_drift] if self.layout.drift else np.full(self.x.shape[0], np.nan)


@dataclass
class FgoResult(_States):
    """x (N, nx) state of every epoch; cost: the robust cost e(x); iterations: GN/LM steps;
    converged / message; weights: final IRLS weights per kind; costs: e(x) after each step;
    optim: the last course_lib.optim result; Sigma_newest: covariance of the newest state."""

    x: np.ndarray
    layout: StateLayout
    cost: float
    iterations: int
    converged: bool
    message: str
    weights: dict = field(default_factory=dict)
    costs: list = field(default_factory=list)
    optim: object = None
    Sigma_newest: np.ndarray | None = None



def solve(graph: FactorGraph, x0, *, method: str = "lm", max_iter: int = 50, tol: float = 1e-12,
          rtol: float = 1e-12, xtol: float = 1e-10, gtol: float = 1e-10, irls_max_iter: int = 100,
          covariance: bool = True, tau: float = 1e-10) -> FgoResult:
    """Minimise the graph's cost from x0 (N, nx) or (N * nx,) by LM ('lm') or Gauss-Newton ('gn').

    Without robust kernels: one call of course_lib.optim with the banded linear solver. With
    kernels: IRLS, one GN/LM step per reweighting (weights from the current estimate), until the
    robust cost stops decreasing (relative change <= rtol) or the step is small.
    max_iter bounds the total number of steps; max_iter=1 gives the one-iteration estimate.
    LM damps with D = I and mu0 = tau max(diag(J^T J)) (optim's rule): a small tau starts near the
    Gauss-Newton step, which a good initial guess (WLS) deserves; failed steps raise mu.
    """
    if method not in ("lm", "gn"):
        raise ValueError(f"method must be 'lm' (Levenberg-Marquardt) or 'gn' (Gauss-Newton), got {method!r}")
    graph._finalize()
    x = as_array("x0", x0, finite=False).ravel().copy()
    if x.size != graph.n:
        raise ValueError(f"x0 must have N * nx = {graph.N} * {graph.nx} = {graph.n} entries, got {x.size}")
    if not np.all(np.isfinite(x)):
        j = int(np.argmax(~np.isfinite(x)))
        raise ValueError(f"x0 is NaN at state '{graph.layout.names[j % graph.nx]}' of epoch {j // graph.nx}")
    graph.reset_weights()
    ab0 = graph.information_banded(x)
    try:  # an unobservable state is reported by name before iterating
        sla.cholesky_banded(ab0, lower=False, check_finite=False)
    except np.linalg.LinAlgError as exc:
        raise FgoError(graph._explain_singular(exc)) from None
    kw = dict(tol=tol, rtol=rtol, xtol=xtol, gtol=gtol, linear_solver=graph.linear_solver)
    run = (lambda x_, n_, mu_: optim.gauss_newton(graph.residual, graph.jacobian, x_, max_iter=n_, **kw)) \
        if method == "gn" else \
        (lambda x_, n_, mu_: optim.levenberg_marquardt(graph.residual, graph.jacobian, x_, max_iter=n_,
                                                       mu0=mu_, scaling=False, **kw))
    mu = float(tau * ab0[graph.u].max())
    if not graph.robust:
        res = run(x, max_iter, mu)
        _raise_if_singular(res)
        x = res.x
        costs = [float(c) for c in res.costs]
        iters, converged, message, weights = res.iterations, res.converged, res.message, {}
    else:
        graph.update_weights(x)
        costs = [graph.cost(x)]
        iters, converged, message, res = 0, False, "", None
        for _ in range(irls_max_iter):
            res = run(x, 1, mu)
            _raise_if_singular(res)
            if method == "lm" and res.history:
                mu = res.history[-1].mu
            step = float(np.linalg.norm(res.x - x))
            iters += res.iterations
            x = res.x
            graph.update_weights(x)
            costs.append(graph.cost(x))
            small = step <= xtol * (float(np.linalg.norm(x)) + xtol)
            if abs(costs[-2] - costs[-1]) <= max(tol, rtol * costs[-2]) or small or res.iterations == 0:
                converged, message = True, "IRLS: robust cost decrease below tolerance"
                break
            if iters >= max_iter:
                message = f"IRLS stopped after max_iter={max_iter} steps"
                break
        weights = {k.name: k.weights(r) for k, (r, _) in zip(graph.kinds, graph._eval(x)) if k.loss is not None}
        if not message:
            message = f"IRLS stopped after irls_max_iter={irls_max_iter} reweightings"
    Sigma = graph.marginal_covariance(x, -1) if covariance else None
    return FgoResult(x=x.reshape(graph.N, graph.nx), layout=graph.layout, cost=graph.cost(x), iterations=iters,
                     converged=converged, message=message, weights=weights, costs=costs, optim=res,
                     Sigma_newest=Sigma)


def _raise_if_singular(res):
    if not res.converged and "singular" in res.message:
        raise FgoError(res.message)


# ---- GNSS graphs ------------------------------------------------------------------------------------

@dataclass
class GnssFgoConfig:
    """Factors and noise of a GNSS factor graph (the same models as the EKF of course_lib.kalman).

    motion: 'cv' constant-velocity factors (state with velocity), 'doppler_velocity' the
      GraphGNSSLib between-factor p_{k+1} - p_k = dt v_dop (state without velocity; v_dop from
      gnss.velocity_ls), or None (epochs tied only by the clock).
    use_doppler: pseudorange-rate factors (needs velocity in the state, i.e. motion='cv').
    accel_psd_enu_m2ps3: white-acceleration PSD (east, north, up) [m^2/s^3] of the CV model,
      rotated to ECEF at the first position.
    bias_psd_m2ps, drift_psd_m2ps3: receiver clock PSDs (kalman.clock_q); clock=False leaves the
      clock factors out.
    loss / loss_k: robust kernel (course_lib.robust name) on the pseudorange factors (and on the
      pseudorange-rate factors when robust_doppler).
    sigma_vel_mps: 1-sigma of the Doppler velocity in the 'doppler_velocity' motion factor.
    clock_jump_m: a change of the initial clock bias between epochs larger than this (beyond
      dt * drift) is taken as a receiver clock jump: the bias continuity is cut there.
    """

    motion: str | None = "cv"
    use_doppler: bool = True
    accel_psd_enu_m2ps3: tuple = (0.5, 0.5, 0.1)
    clock: bool = True
    bias_psd_m2ps: float = 1.0
    drift_psd_m2ps3: float = 1.0
    isb_psd_m2ps: float = 1e-4
    loss: str | None = None
    loss_k: float | None = None
    robust_doppler: bool = False
    sigma_vel_mps: float = 0.3
    clock_jump_m: float = 1000.0

    def __post_init__(self):
        if self.motion not in ("cv", "doppler_velocity", None):
            raise ValueError(f"motion must be 'cv', 'doppler_velocity' or None, got {self.motion!r}")
        if self.use_doppler and self.motion != "cv":
            raise ValueError("use_doppler (pseudorange-rate factors) needs motion='cv' (velocity states)")
        for name in ("bias_psd_m2ps", "drift_psd_m2ps3", "sigma_vel_mps", "clock_jump_m"):
            positive(name, getattr(self, name))
        a = np.asarray(self.accel_psd_enu_m2ps3, dtype=float)
        if a.shape != (3,) or np.any(~(a > 0)):
            raise ValueError(f"accel_psd_enu_m2ps3 must be three positive PSDs (E, N, U), got {self.accel_psd_enu_m2ps3!r}")

    def layout(self, meas: gnss.GnssMeasurements) -> StateLayout:
        return StateLayout.for_measurements(meas, velocity=self.motion == "cv",
                                            drift=self.clock or self.use_doppler)

    def loss_fn(self):
        return None if self.loss is None else robust.get(self.loss, self.loss_k)


def _accel_psd_ecef(config: GnssFgoConfig, pos_ecef_m) -> np.ndarray:
    from . import geodesy

    lat, lon, _ = geodesy.ecef_to_lla(np.asarray(pos_ecef_m, dtype=float))
    R = geodesy.rot_enu_ecef(lat, lon)
    return R.T @ np.diag(np.asarray(config.accel_psd_enu_m2ps3, dtype=float)) @ R


def _fill_nan(t, v):
    """Linear interpolation in time t over the NaN entries of each column of v (N, k), constant
    beyond the ends; a column without any value copies the first column that has values."""
    v = np.array(v, dtype=float, copy=True)
    ok = np.isfinite(v)
    if not ok.any():
        return None
    for j in range(v.shape[1]):
        if ok[:, j].any() and not ok[:, j].all():
            v[~ok[:, j], j] = np.interp(t[~ok[:, j]], t[ok[:, j]], v[ok[:, j], j])
    donor = int(np.argmax(ok.any(axis=0)))
    for j in range(v.shape[1]):
        if not ok[:, j].any():
            v[:, j] = v[:, donor]
    return v


def initial_states(meas: gnss.GnssMeasurements, layout: StateLayout) -> np.ndarray:
    """Initial guess x0 (N, nx) from epoch-by-epoch WLS (gnss.wls) and Doppler velocity (gnss.velocity_ls).

    Epochs WLS cannot solve are interpolated in time; velocity and drift come from
    gnss.velocity_ls where available, else from differences of the WLS positions and biases.
    Without any solvable epoch the guess is the Earth's centre with zero clock (Gauss-Newton
    converges from there for pseudoranges, more slowly)."""
    N, t = meas.n_epochs, meas.t_s
    X = np.zeros((N, layout.nx))
    pos = bias = None
    try:
        w = gnss.wls(meas)
        pos = _fill_nan(t, np.where(w.ok[:, None], w.pos_ecef_m, np.nan))
        b = np.asarray(w.clock_bias_m, dtype=float).reshape(N, -1)
        bias = _fill_nan(t, np.where(w.ok[:, None], b, np.nan)) if b.shape[1] == layout.n_sys else None
    except (AttributeError, ValueError, np.linalg.LinAlgError):
        pass
    if pos is None:
        return X
    X[:, 0:3] = pos
    if bias is not None:
        X[:, layout.bias] = bias
    vel = drift = None
    if layout.velocity or layout.drift:
        try:
            v = gnss.velocity_ls(meas, pos)
            vel = _fill_nan(t, v.vel_ecef_mps)
            drift = _fill_nan(t, np.asarray(v.clock_drift_mps, dtype=float).reshape(N, 1))
        except (AttributeError, ValueError, TypeError, np.linalg.LinAlgError):
            pass
    if N > 1:
        if vel is None:
            vel = np.gradient(pos, t, axis=0)
        if drift is None and bias is not None:
            db = np.diff(bias[:, 0]) / np.diff(t)
            drift = np.full((N, 1), float(np.median(db)))
    if layout.velocity and vel is not None:
        X[:, layout.vel] = vel
    if layout.drift and drift is not None:
        X[:, layout.i_drift] = drift[:, 0]
    return X


def _clock_jumps(t, X0, layout, threshold_m) -> np.ndarray:
    """Epochs k after which the initial clock bias jumps by more than threshold (beyond dt * drift)."""
    if X0.shape[0] < 2:
        return np.zeros(0, np.int64)
    b = X0[:, layout.bias.start]
    d = X0[:, layout.i_drift] if layout.drift else np.zeros(X0.shape[0])
    step = np.diff(b) - np.diff(t) * d[:-1]
    return np.flatnonzero(np.abs(step) > threshold_m)


def build_gnss_graph(meas: gnss.GnssMeasurements, config: GnssFgoConfig | None = None, *, x0=None,
                     vel_doppler_ecef_mps=None, layout: StateLayout | None = None,
                     weak_prior_m: float = 1e6) -> tuple:
    """The tightly coupled GNSS factor graph of `meas` and its initial guess: (graph, x0 (N, nx)).

    Pseudorange factors on every usable row, pseudorange-rate factors (config.use_doppler), motion
    factors (config.motion) and clock factors between consecutive epochs. A clock bias whose
    constellation has no measurement at all gets a weak prior (sigma weak_prior_m) so the
    problem stays well posed (sliding windows over a stretch without that constellation)."""
    config = config or GnssFgoConfig()
    if not isinstance(meas, gnss.GnssMeasurements):
        raise TypeError(f"meas must be a GnssMeasurements, got {type(meas).__name__}")
    layout = layout or config.layout(meas)
    N = meas.n_epochs
    X0 = initial_states(meas, layout) if x0 is None else as_array("x0", x0, shape=(N, layout.nx)).copy()
    G = FactorGraph(N, layout)
    loss = config.loss_fn()
    G.add_pseudorange(meas, loss=loss)
    if config.use_doppler:
        G.add_pseudorange_rate(meas, loss=loss if config.robust_doppler else None)
    if N > 1 and config.motion == "cv":
        G.add_constant_velocity(meas.t_s, _accel_psd_ecef(config, X0[0, 0:3] if np.any(X0[0, 0:3]) else
                                                          np.array([6378137.0, 0, 0])))
    elif N > 1 and config.motion == "doppler_velocity":
        v = vel_doppler_ecef_mps
        if v is None:
            try:
                v = gnss.velocity_ls(meas, X0[:, 0:3]).vel_ecef_mps
            except AttributeError:
                raise FgoError("motion='doppler_velocity' needs vel_doppler_ecef_mps (gnss.velocity_ls "
                               "is not available)") from None
        v = np.asarray(v, dtype=float)
        ok = np.flatnonzero(np.all(np.isfinite(v[:-1]), axis=1))
        G.add_doppler_velocity(meas.t_s, v, config.sigma_vel_mps, epochs=ok)
    if N > 1 and config.clock:
        jumps = _clock_jumps(meas.t_s, X0, layout, config.clock_jump_m)
        G.add_clock(meas.t_s, config.bias_psd_m2ps, config.drift_psd_m2ps3, isb_psd_m2ps=config.isb_psd_m2ps,
                    break_bias_after=jumps)
    seen = np.isin(np.asarray(layout.systems), meas.system[np.isfinite(meas.pr_m)])
    if not seen.all():
        idx = np.asarray(layout.indices("bias"))[~seen]
        G.add_prior(0, idx, X0[0, idx], weak_prior_m, name="weak clock prior")
    return G, X0


def solve_gnss(meas: gnss.GnssMeasurements, config: GnssFgoConfig | None = None, *, method: str = "lm",
               x0=None, max_iter: int = 100, start_from_l2: bool = True, **kw) -> FgoResult:
    """Batch GNSS FGO: build_gnss_graph then solve (all epochs at once: a smoother, not a filter).

    x0 (N, nx): initial states (default: initial_states, i.e. WLS). A robust config is started from
    the L2 solution (start_from_l2): Cauchy / Geman-McClure from a poor start lose inliers too.
    The result carries the graph (result.graph)."""
    config = config or GnssFgoConfig()
    G, X0 = build_gnss_graph(meas, config, x0=x0)
    if config.loss is not None and start_from_l2:
        cfg2 = GnssFgoConfig(**{**config.__dict__, "loss": None})
        G2, _ = build_gnss_graph(meas, cfg2, x0=X0)
        X0 = solve(G2, X0, method=method, max_iter=max_iter, covariance=False).x
    res = solve(G, X0, method=method, max_iter=max_iter, **kw)
    res.graph = G
    return res


# ---- sliding window ------------------------------------------------------------------------------

@dataclass
class SlidingWindowResult(_States):
    """x (N, nx): causal estimates, row k the newest state of the window ending at epoch k (a
    filter's output, using epochs <= k only); Sigma (N, nx, nx) its marginal covariance;
    x_lagged (N, nx): the estimate of epoch k when it leaves the window (a fixed-lag smoother,
    using epochs <= k + window - 1; the last window's states at the end); iterations (N,) GN/LM
    steps per window; window: the window length; last: the last window's FgoResult."""

    x: np.ndarray
    layout: StateLayout
    Sigma: np.ndarray
    iterations: np.ndarray
    window: int
    x_lagged: np.ndarray | None = None
    last: FgoResult | None = None

    @property
    def pos_lagged_ecef_m(self) -> np.ndarray:
        return self.x_lagged[:, 0:3]



def _weak_sigmas(layout: StateLayout) -> np.ndarray:
    """1-sigma of the weak start prior: 100 m, 30 m/s, 1e4 m per clock bias, 1e3 m/s drift."""
    s = [100.0] * 3 + ([30.0] * 3 if layout.velocity else []) + [1e4] * layout.n_sys
    s += [1e3] if layout.drift else []
    return np.asarray(s + [1.0] * len(layout.extra))


def _predict_state(x_prev: np.ndarray, layout: StateLayout, dt: float) -> np.ndarray:
    """Constant-velocity / clock-drift prediction of the next state (the warm start of a new epoch)."""
    x = x_prev.copy()
    if layout.velocity:
        x[0:3] += dt * x_prev[layout.vel]
    if layout.drift:
        x[layout.bias] += dt * x_prev[layout.i_drift]
    return x


def _marginalize_oldest(G_full: FactorGraph, first: int, x2: np.ndarray, prior):
    """Schur complement: fold epoch `first` into a Gaussian prior on epoch first + 1.

    The factors touching the old state (its prior, its measurements, the motion and clock factors
    to the next state) are linearized at the current estimate x2 (2, nx): with H = J^T J and
    g = J^T r split into old (o) and next (n) blocks,
        Lambda = H_nn - H_no H_oo^{-1} H_on,   b = g_n - H_no H_oo^{-1} g_o,
    the prior on x_n is N(mean = x_n - Lambda^{-1} b, Sigma = Lambda^{-1}). Robust factors enter
    with their IRLS weights at x2."""
    G = G_full.window(first, first + 1, touching_first_only=True)
    if prior is not None:
        G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
    nx = G.nx
    if not G.kinds:  # nothing to fold: the next state gets no information from the old one
        return None
    G._finalize_loose()
    x = x2.ravel()
    if G.robust:
        G.update_weights(x)
    J = G.jacobian(x)
    J = J.toarray() if sp.issparse(J) else J
    r = G.residual(x)
    H, g = J.T @ J, J.T @ r
    Hoo, Hon, Hnn = H[:nx, :nx], H[:nx, nx:], H[nx:, nx:]
    Hoo = Hoo + 1e-12 * max(np.trace(Hoo), 1.0) / nx * np.eye(nx)
    K = np.linalg.solve(Hoo, np.column_stack([Hon, g[:nx]]))
    Lam = Hnn - Hon.T @ K[:, :nx]
    b = g[nx:] - Hon.T @ K[:, nx]
    Lam = 0.5 * (Lam + Lam.T) + 1e-12 * max(np.trace(Lam), 1.0) / nx * np.eye(nx)
    Sigma = np.linalg.inv(Lam)
    Sigma = 0.5 * (Sigma + Sigma.T)
    return x2[1] - Sigma @ b, Sigma


def sliding_window(meas: gnss.GnssMeasurements, window: int, config: GnssFgoConfig | None = None, *,
                   method: str = "gn", max_iter: int = 20, x0=None, marginalize: bool = True,
                   prior=None, rtol: float = 1e-7) -> SlidingWindowResult:
    """Causal sliding-window FGO: at each epoch k solve the graph of epochs k-window+1 .. k.

    The factors are those of the batch graph (build_gnss_graph), cut to the window. Warm start:
    the previous window's solution, the new epoch predicted by the motion model.
    Marginalization (marginalize=True, the default): when an epoch leaves the window, the factors
    touching it are folded into a Gaussian prior on the next epoch by the Schur complement,
    linearized at the current estimate. Why: dropping old epochs outright would forget all past
    information (window 1 would be WLS); with marginalization the window keeps it in summary form,
    window 1 with one Gauss-Newton step is the EKF and window 1 iterated the iterated EKF, and a
    window covering all epochs is the batch solution. The price: the marginalized factors keep
    the linearization of the moment they left (no later relinearization, as in any filter).
    max_iter=1: one GN step per window (the EKF-like estimate).
    rtol: relative cost decrease that ends the iterations of one window.
    prior: optional (mean (nx,), Sigma (nx, nx)) on the first epoch, like an EKF's x0, P0. Without
    one, a first window that does not observe every state (too few satellites, window 1 without
    Doppler) gets a weak prior around the initial guess (100 m, 30 m/s, 1e4 m, 1e3 m/s).
    """
    config = config or GnssFgoConfig()
    W = int(window)
    if W < 1:
        raise ValueError(f"window must be at least 1 epoch, got {window!r}")
    G_full, X_init = build_gnss_graph(meas, config, x0=x0)
    layout = G_full.layout
    N, nx = meas.n_epochs, layout.nx
    bias_idx = layout.indices("bias")
    jumps = set(int(k) for kind in G_full.kinds if kind.name == "clock drift" for k in kind.epochs)
    out = np.zeros((N, nx))
    lagged = np.zeros((N, nx))
    Sig = np.zeros((N, nx, nx))
    iters = np.zeros(N, np.int64)
    start = 0
    if prior is not None:
        prior = (as_array("prior mean", prior[0], shape=(nx,)), as_array("prior Sigma", prior[1], shape=(nx, nx)))
    Xw = X_init[0:1].copy()
    last = None
    seen_rows = np.isfinite(meas.pr_m)
    for k in range(N):
        if k > 0:
            x_new = _predict_state(Xw[-1], layout, meas.t_s[k] - meas.t_s[k - 1])
            if (k - 1) in jumps:
                x_new[bias_idx] = X_init[k, bias_idx]
            Xw = np.vstack([Xw, x_new])
            if Xw.shape[0] > W:  # the oldest epoch leaves the window
                lagged[start] = Xw[0]
                if marginalize:
                    prior = _marginalize_oldest(G_full, start, Xw[0:2], prior)
                start += 1
                Xw = Xw[1:]
        G = G_full.window(start, k)
        if prior is not None:
            G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
        else:  # a constellation not seen yet in this window: a weak prior keeps its bias defined
            rows = seen_rows & (meas.epoch >= start) & (meas.epoch <= k)
            unseen = ~np.isin(np.asarray(layout.systems), meas.system[rows])
            if unseen.any():
                G.add_prior(0, bias_idx[unseen], Xw[0, bias_idx[unseen]], 1e6, name="weak clock prior")
        try:
            res = solve(G, Xw, method=method, max_iter=max_iter, rtol=rtol)
        except FgoError:
            if prior is not None:
                raise
            # the first epochs alone do not observe every state (too few satellites): start the
            # window from a weak prior around the initial guess, as a filter starts from x0, P0
            G.add_prior(0, "all", X_init[start], np.diag(_weak_sigmas(layout) ** 2), name="weak start prior")
            res = solve(G, Xw, method=method, max_iter=max_iter, rtol=rtol)
        Xw = res.x.copy()
        out[k], Sig[k], iters[k], last = Xw[-1], res.Sigma_newest, res.iterations, res
    lagged[start:] = Xw
    return SlidingWindowResult(x=out, layout=layout, Sigma=Sig, iterations=iters, window=W, x_lagged=lagged,
                               last=last)


# ---- the EKF-vs-FGO experiment (notebook 13, benchmarks/ekf_vs_fgo.py) ----------------------------

ROBUST_CONFIG = dict(loss="cauchy", loss_k=2.3849)
"""The robust kernel of the comparison: Cauchy on the pseudorange factors (started from L2)."""


def window_study(meas: gnss.GnssMeasurements, *, windows=(5, 10, 30), config: GnssFgoConfig | None = None,
                 lagged: bool = True, x0=None) -> dict:
    """Positions (N, 3) of the paper's window table: EKF, FGO window 1 with one iteration, window 1
    iterated, the given windows, and the batch; every FGO with `config` (default: Cauchy).

    lagged=True reports each epoch when it leaves the window (a fixed-lag smoother, as windowed FGO
    is used for smoothing); the causal (newest-state) estimates are returned under '... causal'.
    The EKF is course_lib.kalman.gnss_ekf with its defaults (the same process and noise models)."""
    from .kalman import gnss_ekf

    config = config or GnssFgoConfig(**ROBUST_CONFIG)
    out = {"EKF": gnss_ekf(meas).pos_ecef_m}
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else x0
    for label, W, it in [("FGO window 1, 1 iteration", 1, 1), ("FGO window 1, iterated", 1, 20)] + \
            [(f"FGO window {w}", w, 20) for w in windows]:
        s = sliding_window(meas, W, config, x0=X0, max_iter=it)
        out[label] = s.pos_lagged_ecef_m if lagged else s.pos_ecef_m
        if W > 1:
            out[label + " causal"] = s.pos_ecef_m
    out["FGO batch"] = solve_gnss(meas, config, x0=X0, covariance=False).pos_ecef_m
    return out


def gain_split(meas: gnss.GnssMeasurements, *, config: GnssFgoConfig | None = None, x0=None,
               wls_result=None) -> dict:
    """Positions (N, 3) separating the two sources of FGO's gain over WLS:
    'WLS'; 'robust only' (robust kernel, no factor between epochs: epoch-by-epoch robust WLS);
    'time only' (motion, clock and Doppler factors, L2); 'robust + time' (the full graph)."""
    config = config or GnssFgoConfig(**ROBUST_CONFIG)
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else x0
    w = gnss.wls(meas) if wls_result is None else wls_result
    l2 = solve_gnss(meas, GnssFgoConfig(**{**config.__dict__, "loss": None}), x0=X0, covariance=False)
    return {"WLS": w.pos_ecef_m,
            "robust only": _epochwise_robust(meas, config, X0, layout),
            "time only": l2.pos_ecef_m,
            "robust + time": solve_gnss(meas, config, x0=l2.x, covariance=False, start_from_l2=False).pos_ecef_m}


def _epochwise_robust(meas, config, X0, layout) -> np.ndarray:
    """Robust pseudorange-only estimate of every epoch on its own (no factor between epochs):
    epochs with fewer than 3 + (constellations seen) satellites are NaN; a constellation absent
    from an epoch gets a weak prior on its bias there."""
    lay = StateLayout(n_sys=layout.n_sys, velocity=False, drift=False, systems=layout.systems)
    N = meas.n_epochs
    usable = np.isfinite(meas.pr_m)
    n_sat = np.bincount(meas.epoch[usable], minlength=N)
    sys_seen = np.zeros((N, lay.n_sys), bool)
    s_idx = np.searchsorted(np.asarray(lay.systems), meas.system[usable])
    sys_seen[meas.epoch[usable], s_idx] = True
    ok = n_sat >= 3 + sys_seen.sum(axis=1)
    G = FactorGraph(N, lay)
    G.add_pseudorange(meas, rows=ok[meas.epoch], loss=config.loss_fn())
    X = np.zeros((N, lay.nx))
    X[:, 0:3] = X0[:, 0:3]
    X[:, lay.bias] = X0[:, layout.bias]
    for s in range(lay.n_sys):
        e = np.flatnonzero(~sys_seen[:, s] | ~ok)
        if e.size:
            G.add_prior(e, [lay.bias.start + s], X[e, lay.bias.start + s][:, None], 1e6, name=f"weak prior b{s}")
    e = np.flatnonzero(~ok)
    if e.size:
        G.add_prior(e, "pos", X[e, 0:3], 1e6, name="weak position prior")
    pos = solve(G, X, covariance=False).x[:, 0:3].copy()
    pos[~ok] = np.nan
    return pos


def _observable_each_epoch(meas, layout) -> bool:
    return bool(np.all(meas.satellites_per_epoch() >= 3 + layout.n_sys))


# ---- GNSS/INS --------------------------------------------------------------------------------------

def imu_increments(imu_meas, t_s, att_rpy_rad, b_accel_mps2, b_gyro_radps, origin_lla):
    """Mechanized increments between GNSS epochs: (dp_ecef_m, dv_ecef_mps), each (N-1, 3).

    From epoch k to k+1 the strapdown INS of course_lib.ins (flat Earth, ENU at origin_lla) runs
    from p = v = 0 with the attitude att_rpy_rad[k] and the IMU corrected by the biases b_accel[k],
    b_gyro[k] (e.g. the estimates of the closed-loop GNSS/INS filter), trapezoidal samples as in
    ins.mechanize; the ENU increments are rotated to ECEF. imu_meas: ins.ImuMeasurements whose
    samples include every GNSS epoch t_s (N,)."""
    from . import geodesy, ins

    t_imu = np.asarray(imu_meas.t_s, dtype=float)
    t = as_array("t_s", t_s, ndim=1)
    idx = np.clip(np.searchsorted(t_imu, t - 1e-6), 0, t_imu.size - 1)
    if np.any(np.abs(t_imu[idx] - t) > 1e-6):
        raise ValueError("imu_increments: every GNSS epoch must coincide with an IMU sample (1 us)")
    N = t.size
    att = as_array("att_rpy_rad", att_rpy_rad, shape=(N, 3))
    ba = as_array("b_accel_mps2", b_accel_mps2, shape=(N, 3))
    bg = as_array("b_gyro_radps", b_gyro_radps, shape=(N, 3))
    g = imu_meas.g_mps2
    dp, dv = np.zeros((N - 1, 3)), np.zeros((N - 1, 3))
    for k in range(N - 1):
        i0, i1 = idx[k], idx[k + 1]
        f, w = ins.correct_imu(imu_meas.f_body_mps2[i0:i1 + 1], imu_meas.omega_body_radps[i0:i1 + 1],
                               b_accel_mps2=ba[k], b_gyro_radps=bg[k])
        f_mid = (0.5 * (f[1:] + f[:-1])).tolist()
        w_mid = (0.5 * (w[1:] + w[:-1])).tolist()
        dts = np.diff(t_imu[i0:i1 + 1]).tolist()
        s = ins.NavState(np.zeros(3), np.zeros(3), att[k])
        for j in range(len(dts)):
            s = ins.strapdown_step(s, f_mid[j], w_mid[j], dts[j], g_mps2=g)
        dp[k], dv[k] = s.pos_enu_m, s.vel_enu_mps
    R = geodesy.rot_enu_ecef(origin_lla[0], origin_lla[1])
    return dp @ R, dv @ R


def solve_gnss_ins(meas: gnss.GnssMeasurements, dp_ecef_m, dv_ecef_mps, config: GnssFgoConfig | None = None, *,
                   imu_psd_enu_m2ps3=(0.05, 0.05, 0.05), x0=None, **kw) -> FgoResult:
    """Tightly coupled GNSS/INS FGO: pseudorange + Doppler + clock factors as in build_gnss_graph,
    with IMU between-factors (add_imu, increments from imu_increments) instead of the
    constant-velocity model. imu_psd_enu_m2ps3: PSD (E, N, U) of the increments' errors. A robust
    config starts from the L2 solution."""
    config = config or GnssFgoConfig(**ROBUST_CONFIG)
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else as_array("x0", x0, shape=(meas.n_epochs, layout.nx))
    S = _accel_psd_ecef(GnssFgoConfig(accel_psd_enu_m2ps3=tuple(imu_psd_enu_m2ps3)), X0[0, 0:3])

    def graph(loss):
        G = FactorGraph(meas.n_epochs, layout)
        G.add_pseudorange(meas, loss=loss)
        G.add_pseudorange_rate(meas, loss=loss if config.robust_doppler else None)
        G.add_imu(meas.t_s, dp_ecef_m, dv_ecef_mps, S)
        G.add_clock(meas.t_s, config.bias_psd_m2ps, config.drift_psd_m2ps3, isb_psd_m2ps=config.isb_psd_m2ps,
                    break_bias_after=_clock_jumps(meas.t_s, X0, layout, config.clock_jump_m))
        return G

    if config.loss is not None:
        X0 = solve(graph(None), X0, covariance=False).x
    G = graph(config.loss_fn())
    res = solve(G, X0, **kw)
    res.graph = G
    return res
