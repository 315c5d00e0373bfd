"""RTK-FGO: the factor graph of RTK, solved in batch by Gauss-Newton with a sparse linear solve.

Variables: the state X_k = [p_k, v_k] of every epoch, and one SD ambiguity a_j [cycles] per arc j
(a satellite tracked without a slip): an ambiguity is *one variable for the whole arc*, where the
EKF carries it as a state through time. Factors, each a whitened residual (r = h(x) - z):

    motion     Q_k^{-1/2} (X_k - F_k X_{k-1})                       constant velocity, white acceleration
    DD phase   W_k [D (SD rho(p_k) + lambda a_arc(k)) - D lambda SD phi_k]
    DD code    W_k [D SD rho(p_k) - D SD P_k]                       W_k^T W_k = R_k^{-1} (course_lib.rtk.fixing)
    priors     X_0 around the first DD code solution; every a_j around its code-minus-phase start
               value with sigma_amb0_cyc, as a new ambiguity of the EKF (the DDs leave one common
               ambiguity per constellation unobservable; the prior picks it)

Robust kernels (course_lib.robust, the same objects as the GNSS factor graph) act on the whitened
measurement rows by iteratively reweighted Gauss-Newton. The normal equations J^T J dx = -J^T r are
block-banded in the states plus a dense ambiguity border: scipy.sparse LU solves them.
Fixing, per epoch: the DD ambiguities of the arcs present and their covariance (from the inverse of
J^T J) go to LAMBDA, and X_k is conditioned on the integers, as in the EKF.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import optim, robust
from ..optim import Status
from ..kalman import white_acceleration_q
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fixing import dd_observation, fix_state
from .measurements import RtkMeasurements, dd_code_position, detect_cycle_slips, single_difference

__all__ = ["rtk_fgo", "ambiguity_arcs", "arcs_of"]


def arcs_of(meas: RtkMeasurements, cfg: RtkConfig):
    """The rows a graph uses, the cycle slips and the ambiguity arcs: (use (N, m) bool, slips (N, m)
    bool, arc (N, m) int, n_arc), under cfg's elevation mask and slip threshold."""
    use = meas.usable(cfg.elevation_mask_deg)
    slips = detect_cycle_slips(meas, elevation_mask_deg=cfg.elevation_mask_deg, threshold_m=cfg.slip_threshold_m)
    arc, n_arc = ambiguity_arcs(use, slips)
    return use, slips, arc, n_arc


def ambiguity_arcs(use, slips):
    """Arc index (N, S) of every usable (epoch, satellite), -1 elsewhere: a new arc starts at
    every slip (slips mark the first epoch of each arc)."""
    N, S = use.shape
    arc = np.full((N, S), -1, dtype=np.int64)
    count = 0
    current = np.full(S, -1)
    for k in range(N):
        for s in np.flatnonzero(use[k]):
            if slips[k, s] or current[s] < 0:
                current[s] = count
                count += 1
            arc[k, s] = current[s]
    return arc, count


class _Rows:
    """COO accumulator of whitened residual rows."""

    def __init__(self):
        self.r, self.i, self.j, self.v, self.n = [], [], [], [], 0

    def add(self, r, cols, J):
        m = r.size
        rows = np.repeat(np.arange(self.n, self.n + m), len(cols))
        self.i.append(rows)
        self.j.append(np.tile(cols, m))
        self.v.append(J.ravel())
        self.r.append(r)
        self.n += m

    def matrices(self, n_var):
        J = sp.csr_matrix((np.concatenate(self.v), (np.concatenate(self.i), np.concatenate(self.j))),
                          shape=(self.n, n_var))
        return J, np.concatenate(self.r)


def _initial(meas, cfg, use, arc, n_arc):
    N = meas.n_epochs
    X = np.zeros((N, 6))
    good = np.zeros(N, bool)
    for k in range(N):
        idx = np.flatnonzero(use[k])
        if idx.size >= 4:
            try:
                X[k, :3] = dd_code_position(meas, k, idx)
                good[k] = True
            except ValueError:
                pass
    if not good.any():
        raise ValueError("fewer than 4 common satellites at every epoch: no RTK solution")
    t = meas.t_s
    for c in range(3):
        X[:, c] = np.interp(t, t[good], X[good, c])
    a0 = np.zeros(n_arc)
    cnt = np.zeros(n_arc)
    kk, ss = np.nonzero(arc >= 0)
    cmc = (single_difference(meas.phase_rover_cyc[kk, ss], meas.phase_base_cyc[kk, ss])
           - single_difference(meas.pr_rover_m[kk, ss], meas.pr_base_m[kk, ss]) / meas.wavelength_m[ss])
    np.add.at(a0, arc[kk, ss], cmc)
    np.add.at(cnt, arc[kk, ss], 1.0)
    return X, a0 / np.maximum(cnt, 1.0), good


def _linearize(meas, cfg, use, arc, X, a, X0, a0, loss, whiten_cache):
    """Whitened residuals and Jacobian of the whole graph at (X, a), the measurement rows reweighted
    by the kernel (IRLS: sqrt(w(u)) u and sqrt(w(u)) J, so that J^T r is the gradient of the robust
    cost); returns J (sparse), r and the robust cost e = sum 0.5 r^2 (priors, motion) + sum rho(u)."""
    N = meas.n_epochs
    n_x = 6 * N
    rows = _Rows()
    # priors
    s0 = np.array([cfg.sigma_pos0_m] * 3 + [cfg.sigma_vel0_mps] * 3)
    rows.add((X[0] - X0[0]) / s0, np.arange(6), np.diag(1.0 / s0))
    n_arc = a.size
    rows.add((a - a0) / cfg.sigma_amb0_cyc, n_x + np.arange(n_arc), np.eye(n_arc) / cfg.sigma_amb0_cyc)
    # motion
    t = meas.t_s
    for k in range(1, N):
        Wq, F = whiten_cache[k]
        r = Wq @ (X[k] - F @ X[k - 1])
        cols = np.r_[np.arange(6 * (k - 1), 6 * k), np.arange(6 * k, 6 * k + 6)]
        rows.add(r, cols, np.hstack([-Wq @ F, Wq]))
    e = 0.5 * float(np.concatenate(rows.r) @ np.concatenate(rows.r))
    for k in range(N):
        idx = np.flatnonzero(use[k])
        if idx.size < 4:
            continue
        obs = dd_observation(meas, k, idx, X[k, :3], a[arc[k, idx]], sigma_phase_m=cfg.sigma_phase_m,
                             sigma_pr_m=cfg.sigma_pr_m)
        if obs.n_dd < 3:
            continue
        L = np.linalg.cholesky(obs.R)
        W = np.linalg.inv(L)
        r = W @ obs.r
        Jk = np.hstack([W @ obs.J_pos, W @ obs.J_amb])
        e += float(np.sum(loss.rho(r)))
        if loss.name != "L2":
            w = np.sqrt(np.clip(loss.weight(r), 1e-12, None))
            r, Jk = w * r, w[:, None] * Jk
        rows.add(r, np.r_[6 * k + np.arange(3), n_x + arc[k, idx]], Jk)
    J, r = rows.matrices(n_x + n_arc)
    return J, r, e


def _check_jacobian(meas, cfg, use, arc, X, a, X0, a0, cache):
    """The graph's Jacobian against central differences of its residual (L2 rows) at (X, a), along
    4 random directions (course_lib.optim.check_jacobian): a wrong sign or factor in a factor
    raises optim.JacobianError before any iteration."""
    N, n_x = meas.n_epochs, 6 * meas.n_epochs

    def lin(z):
        return _linearize(meas, cfg, use, arc, z[:n_x].reshape(N, 6), z[n_x:], X0, a0, robust.L2(), cache)

    optim.check_jacobian(lambda z: lin(z)[1], lambda z: lin(z)[0], np.r_[X.ravel(), a], directions=4)


def rtk_fgo(meas: RtkMeasurements, config: RtkConfig | None = None, *, max_iter: int = 20, tol: float = 1e-10,
            xtol: float | None = None, gtol: float | None = None, check_jacobian: bool = True,
            **overrides) -> RtkResult:
    """Batch RTK factor graph over all epochs (see the module docstring); keyword overrides of RtkConfig.

    Gauss-Newton (iteratively reweighted with a kernel) with the stopping rules of course_lib.optim:
    converged when the Gauss-Newton step at x is small against x in the scaled norm
    (||D dx|| <= xtol ||D x||) or the gradient cosine of the (robust) cost is <= gtol; tol sets
    both. Otherwise converged=False with the reason: max_iter, a singular J^T J, or a stall (the
    cost flat and the step no longer shrinking: the rounding floor). check_jacobian: compare the
    graph's Jacobian with finite differences at the start (4 directional probes)."""
    cfg = replace(config or RtkConfig(), **overrides)
    xtol, gtol = optim.tolerances(tol, xtol, gtol)
    t_start = time.perf_counter()
    N = meas.n_epochs
    use, slips, arc, n_arc = arcs_of(meas, cfg)
    X0, a0, good = _initial(meas, cfg, use, arc, n_arc)
    X, a = X0.copy(), a0.copy()
    S_acc = accel_psd_ecef(X0[np.argmax(good), :3], cfg.accel_psd_h_m2ps3, cfg.accel_psd_v_m2ps3)
    t = meas.t_s
    cache = {}
    for k in range(1, N):
        dt = t[k] - t[k - 1]
        F = np.eye(6)
        F[0:3, 3:6] = np.eye(3) * dt
        cache[k] = (np.linalg.inv(np.linalg.cholesky(white_acceleration_q(dt, S_acc))), F)
    if check_jacobian:
        _check_jacobian(meas, cfg, use, arc, X, a, X0, a0, cache)
    loss = cfg.loss_fn
    n_x = 6 * N
    history, status, why = [], Status.MAX_ITER, f"stopped after max_iter={max_iter} iterations"
    e_prev, rel_prev, steps = np.inf, np.inf, 0
    for k in range(max_iter + 1):
        J, r, e = _linearize(meas, cfg, use, arc, X, a, X0, a0, loss, cache)
        history.append(e)
        try:
            lu = spla.splu((J.T @ J).tocsc())
        except RuntimeError:
            status, why = Status.SINGULAR, "J^T J is singular (a variable without a factor that fixes it)"
            break
        dx = lu.solve(-np.asarray(J.T @ r))
        cos, rel, _ = optim.optimality(J, r, np.r_[X.ravel(), a], dx)
        if cos <= gtol or rel <= xtol:
            status = Status.CONVERGED
            why = (f"gradient test (cosine <= gtol={gtol:g})" if cos <= gtol  # values below a tolerance are rounding
                   else f"step test (Gauss-Newton step <= xtol={xtol:g} of ||D x||)")
            if rel <= xtol:  # the step is at the rounding level of x: take it
                X, a, steps = X + dx[:n_x].reshape(N, 6), a + dx[n_x:], steps + 1
            break
        if k == max_iter:
            break
        if abs(e_prev - e) <= 8 * np.finfo(float).eps * e and rel >= rel_prev:
            status, why = Status.STALLED, "the cost is flat and the step stopped shrinking (rounding floor)"
            break
        X, a, steps = X + dx[:n_x].reshape(N, 6), a + dx[n_x:], steps + 1
        e_prev, rel_prev = e, rel
    J, r, cost = _linearize(meas, cfg, use, arc, X, a, X0, a0, loss, cache)
    cos, _, g_norm = optim.optimality(J, r, np.r_[X.ravel(), a])
    lu = spla.splu((J.T @ J).tocsc())
    converged = status is Status.CONVERGED
    msg = (f"converged: {why}; {steps} Gauss-Newton steps" if converged else
           f"not converged: {why}; {steps} Gauss-Newton steps, "
           f"{optim.measure_text('gradient cosine', cos, 'gtol', gtol)}, ||g||_inf = {g_norm:.2g}")
    res = _fix_epochs(meas, cfg, use, arc, X, a, lu, n_x)
    x_rep, cov, x_f, cov_f, fixed, ratio, n_dd, n_fix = res
    return RtkResult(t, x_rep, cov, x_f, cov_f, fixed, ratio, n_dd, n_fix, slips, converged, status, msg, "fgo",
                     cost, history, {**cfg.as_dict(), "mode": "batch", "n_ambiguities": n_arc},
                     time.perf_counter() - t_start)


def _fix_epochs(meas, cfg, use, arc, X, a, lu, n_x):
    """Per-epoch fixing from the batch solution and the blocks of (J^T J)^{-1} it needs."""
    N = meas.n_epochs
    n = lu.shape[0]
    n_arc = n - n_x
    # the blocks of (J^T J)^{-1} needed: the ambiguity columns, and each epoch's 6x6 state block
    C_amb = lu.solve(np.eye(n)[:, n_x:]) if n_arc else np.zeros((n, 0))
    P_states = np.empty((N, 6, 6))
    for c0 in range(0, N, 64):
        c1 = min(N, c0 + 64)
        cols = lu.solve(np.eye(n)[:, 6 * c0:6 * c1])
        for k in range(c0, c1):
            P_states[k] = cols[6 * k:6 * k + 6, 6 * (k - c0):6 * (k - c0) + 6]
    x_f = X.copy()
    cov_f = np.full((N, 6, 6), np.nan)
    x_rep = X.copy()
    cov = np.full((N, 6, 6), np.nan)
    fixed = np.zeros(N, bool)
    ratio = np.full(N, np.nan)
    n_dd = np.zeros(N, np.int64)
    n_fix = np.zeros(N, np.int64)
    for k in range(N):
        Pxx = P_states[k]
        cov_f[k] = cov[k] = 0.5 * (Pxx + Pxx.T)
        idx = np.flatnonzero(use[k])
        if idx.size < 4:
            x_rep[k] = x_f[k] = np.nan
            continue
        obs = dd_observation(meas, k, idx, X[k, :3], a[arc[k, idx]], sigma_phase_m=cfg.sigma_phase_m,
                             sigma_pr_m=cfg.sigma_pr_m)
        n_dd[k] = obs.n_dd
        ja = arc[k, idx]
        fr, x_rep[k], cov[k] = fix_state(X[k], cov_f[k], a[ja], C_amb[n_x + ja][:, ja], C_amb[6 * k:6 * k + 6][:, ja],
                                         obs.D, ratio_threshold=cfg.ratio_threshold, partial=cfg.partial)
        ratio[k], fixed[k], n_fix[k] = fr.ratio, fr.fixed, fr.n_fixed
    return x_rep, cov, x_f, cov_f, fixed, ratio, n_dd, n_fix
