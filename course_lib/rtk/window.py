"""RTK-FGO over a sliding window: the RTK factor graph (course_lib.rtk.graph) of the last `window`
epochs, solved by course_lib.fgo.solve, the older epochs marginalized into a Gaussian prior by
course_lib.fgo.marginalize_oldest (the Schur complement of the GNSS sliding window).

At epoch k the window holds the states X_{k0..k} = [p, v, SD ambiguities]. It is solved from a warm
start (the previous window's solution, the new epoch predicted by the motion model, a new arc's
ambiguity at its code-minus-phase value), and the newest state is reported and fixed as in the
filter (lock counts up to epoch k). When the window is full, the oldest state is marginalized: the
factors that touch it, linearized at the current estimate, give the information over (X_{k0};
X_{k0+1}) and the new prior on X_{k0+1} is

    Lambda' = H_bb - H_ba H_aa^{-1} H_ab,   eta' = g_b - H_ba H_aa^{-1} g_a.

Linear-Gaussian, this gives the RTK-EKF's estimate at the newest epoch for any window length.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .. import fgo, optim
from ..optim import Status
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fgo import arcs_of, lock_counts, solve_reweighted, start_epoch
from .fixing import ar_eligible, fix_epoch
from .graph import RtkGraph
from .measurements import RtkMeasurements

__all__ = ["rtk_fgo_window"]


def _predict(B: RtkGraph, k: int, x_prev, dt: float):
    """Warm start of epoch k: constant velocity; a new arc's ambiguity at code minus phase."""
    x = x_prev.copy()
    x[:3] += dt * x_prev[3:6]
    arc = B.arc
    for s in np.flatnonzero(B.use[k]):
        if arc[k, s] != arc[k - 1, s]:
            x[6 + B.slot_of[s]] = B.cmc[k, s]
    return x


def rtk_fgo_window(meas: RtkMeasurements, window: int = 10, config: RtkConfig | None = None, *,
                   iterations: int = 3, tol: float = 1e-10, check_jacobian: bool = True,
                   **overrides) -> RtkResult:
    """Sliding-window RTK factor graph (see the module docstring); window >= 2 epochs.

    Each window takes at most `iterations` Gauss-Newton steps of course_lib.fgo.solve (optim's
    scaled step and gradient tests to `tol`), warm started; converged=True only when every window's
    solve converged (and, with a kernel, its weights per satellite settled). check_jacobian: the
    first window of two epochs has its Jacobian compared with finite differences."""
    if int(window) < 2:
        raise ValueError(f"window must be at least 2 epochs, got {window!r}")
    optim.tolerances(tol)
    cfg = replace(config or RtkConfig(), **overrides)
    t_start = time.perf_counter()
    N = meas.n_epochs
    use, slips, arc, _ = arcs_of(meas, cfg)
    k0, p0 = start_epoch(meas, use)
    B = RtkGraph(meas, cfg, use, arc, k0, p0, accel_psd_ecef(p0, cfg.accel_psd_h_m2ps3, cfg.accel_psd_v_m2ps3))
    x = np.full((N, 6), np.nan)
    cov = np.full((N, 6, 6), np.nan)
    xf, covf = x.copy(), cov.copy()
    fixed, ratio = np.zeros(N, bool), np.full(N, np.nan)
    n_dd, n_fix = np.zeros(N, np.int64), np.zeros(N, np.int64)
    status = np.full(N, "no solution", dtype=object)
    lock = lock_counts(arc)
    x_start = np.zeros(B.nx)
    x_start[:3] = p0
    for s in np.flatnonzero(use[k0]):
        x_start[6 + B.slot_of[s]] = B.cmc[k0, s]
    Xw, start, prior, weights, not_conv = x_start[None, :], k0, None, {}, []
    for k in range(k0, N):
        if k > k0:
            Xw = np.vstack([Xw, _predict(B, k, Xw[-1], meas.t_s[k] - meas.t_s[k - 1])])
            if Xw.shape[0] > window:  # the oldest epoch leaves the window
                G2 = B.graph(start, start + 1, Xw[:2], weights)
                prior = fgo.marginalize_oldest(G2, 0, Xw[:2], prior)
                start, Xw = start + 1, Xw[1:]
        res, G, weights, why = solve_reweighted(B, start, k, Xw, prior=prior, max_iter=iterations, tol=tol,
                                                check_jacobian=check_jacobian and k == k0 + 1)
        Xw = res.x.copy()
        if not res.converged or why:
            not_conv.append(k)
        Sig = G.marginal_covariance(Xw.ravel(), -1)
        xf[k], covf[k] = Xw[-1, :6], Sig[:6, :6]
        x[k], cov[k] = xf[k], covf[k]
        o = B.observation(k, Xw[-1], weights.get(k))
        if o is None:
            continue
        idx, obs, R, _ = o
        m = obs.n_dd
        phase = replace(obs, r=obs.r[:m], J_pos=obs.J_pos[:m], J_amb=obs.J_amb[:m], R=R[:m, :m])
        ia = 6 + B.slot_of[idx]
        fv, x[k], cov[k] = fix_epoch(phase, xf[k], covf[k], Xw[-1, ia], Sig[np.ix_(ia, ia)], Sig[:6][:, ia], cfg,
                                     ar_eligible(meas, k, idx, lock[k, idx], cfg))
        n_dd[k], ratio[k], fixed[k], n_fix[k], status[k] = m, fv.ratio, fv.fixed, fv.n_fixed, fv.status
    solved = np.isfinite(x[:, 0])
    if not solved.all():
        st = Status.TOO_FEW_MEASUREMENTS
        msg = (f"{int((~solved).sum())} of {N} epochs without a solution (before the first epoch with 4 common "
               "satellites)")
    elif not_conv:
        st = Status.MAX_ITER
        msg = (f"{len(not_conv)} of {N} windows stopped after {iterations} Gauss-Newton steps without passing "
               f"the step or gradient test (tol={tol:g}) or with the weights still changing (first at epoch "
               f"{not_conv[0]})")
    else:
        st = Status.CONVERGED
        msg = (f"every window converged: the scaled step or gradient test held to tol={tol:g} ({N} epochs, "
               f"window {window})")
    return RtkResult(meas.t_s, x, cov, xf, covf, fixed, ratio, n_dd, n_fix, slips, st == Status.CONVERGED,
                     st, msg, "fgo-window", None, None,
                     {**cfg.as_dict(), "mode": "sliding window", "window": int(window)},
                     time.perf_counter() - t_start, status.astype(str))
