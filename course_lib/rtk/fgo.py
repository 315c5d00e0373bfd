"""RTK-FGO: the RTK factor graph (course_lib.rtk.graph, a course_lib.fgo.FactorGraph) over all
epochs, solved by course_lib.fgo.solve: the same solver and stopping rules as GNSS FGO.

Variables: X_k = [p_k, v_k, SD ambiguities] of every epoch; inside an arc (a satellite tracked
without a slip) the ambiguity states are tied by RTKLIB's random walk of 1e-4 cycles/sqrt(s), so
the whole arc informs one ambiguity, where the EKF only has the past. Factors: the start prior,
constant-velocity motion, one prior per arc start (code minus phase, sigma_amb0_cyc, as a new
ambiguity of the EKF: the DDs leave one common ambiguity per constellation unobservable), and the
DD phase and code factor kinds (course_lib.rtk.graph).

Robust kernels give one weight per satellite from its own SD residual, and each epoch's DD
covariance is rebuilt from those weights (course_lib.rtk.robust_sd_weights): the graph is solved,
reweighted at its solution and solved again until the weights settle (iteratively reweighted least
squares; each solve is course_lib.fgo.solve).

Fixing once per set of arcs: the epochs are cut into segments over which the arcs in use do not
change; each segment's DD ambiguities are fixed once, by LAMBDA at its middle epoch (the marginal
covariances of every epoch come from the block-tridiagonal recursion, course_lib.rtk.graph
.block_marginals), validated (course_lib.rtk.fix_epoch), and every epoch of the segment is
conditioned on those integers and validated on its own (GDOP, chi-square).
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .. import fgo, optim
from ..optim import Status
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fixing import ar_eligible, fix_epoch
from .graph import RtkGraph, block_marginals
from .measurements import RtkMeasurements, dd_code_position, detect_cycle_slips

__all__ = ["rtk_fgo", "ambiguity_arcs", "arcs_of", "lock_counts", "start_epoch", "initial_states", "solve_reweighted"]


def lock_counts(arc, *, whole_arc: bool = False) -> np.ndarray:
    """(N, S) epochs each ambiguity has been tracked in its arc up to and including epoch k (a
    filter's lock count), or (whole_arc=True) the arc's length (a smoother's: every epoch of the
    arc informs it); 0 where arc < 0."""
    arc = np.asarray(arc)
    N, S = arc.shape
    out = np.zeros((N, S), np.int64)
    for k in range(N):
        same = (arc[k] >= 0) & (k > 0) & (arc[k] == (arc[k - 1] if k else -2))
        out[k] = np.where(arc[k] >= 0, np.where(same, out[k - 1] + 1 if k else 1, 1), 0)
    if whole_arc:
        length = np.zeros(int(arc.max()) + 1 if arc.size and arc.max() >= 0 else 0, np.int64)
        np.add.at(length, arc[arc >= 0], 1)
        out = np.where(arc >= 0, length[np.maximum(arc, 0)] if length.size else 0, 0)
    return out


def arcs_of(meas: RtkMeasurements, cfg: RtkConfig):
    """The rows a graph uses, the cycle slips and the ambiguity arcs: (use (N, m) bool, slips (N, m)
    bool, arc (N, m) int, n_arc), under cfg's elevation mask and slip-detector settings."""
    use = meas.usable(cfg.elevation_mask_deg)
    slips = slips_of(meas, cfg)
    arc, n_arc = ambiguity_arcs(use, slips)
    return use, slips, arc, n_arc


def slips_of(meas: RtkMeasurements, cfg: RtkConfig):
    """detect_cycle_slips with cfg's mask, phase noise model and thresholds (one call for every estimator)."""
    return detect_cycle_slips(meas, elevation_mask_deg=cfg.elevation_mask_deg, n_sigma=cfg.slip_n_sigma,
                              sigma_phase_m=cfg.sigma_phase_m, sigma_doppler_hz=cfg.sigma_doppler_hz)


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


def start_epoch(meas: RtkMeasurements, use):
    """(k0, p0): the first epoch with a DD code solution (at least 4 common satellites) and that
    solution; ValueError when no epoch has one."""
    for k in range(meas.n_epochs):
        idx = np.flatnonzero(use[k])
        if idx.size >= 4:
            try:
                return k, dd_code_position(meas, k, idx)
            except ValueError:
                continue
    raise ValueError("fewer than 4 common satellites at every epoch: no RTK solution")


def initial_states(meas: RtkMeasurements, B: RtkGraph, use, arc) -> np.ndarray:
    """X0 (N, nx): DD code positions (interpolated over epochs without one), zero velocity, each
    arc's ambiguity at its code-minus-phase value of its first epoch."""
    N = meas.n_epochs
    X = np.zeros((N, B.nx))
    good = np.zeros(N, bool)
    for k in range(N):
        idx = np.flatnonzero(use[k])
        if idx.size >= 4:
            try:
                X[k, :3] = dd_code_position(meas, k, idx)
                good[k] = True
            except ValueError:
                pass
    t = meas.t_s
    for c in range(3):
        X[:, c] = np.interp(t, t[good], X[good, c])
    first = {}
    for k in range(N):
        for s in np.flatnonzero(arc[k] >= 0):
            first.setdefault(int(arc[k, s]), B.cmc[k, s])
            X[k, 6 + B.slot_of[s]] = first[int(arc[k, s])]
    return X


def solve_reweighted(B: RtkGraph, first: int, last: int, X, *, prior=None, max_iter: int = 20, tol: float = 1e-10,
                     check_jacobian: bool = False, max_reweight: int = 20, weight_tol: float = 1e-2):
    """Solve the graph of epochs first..last from X by course_lib.fgo.solve (Gauss-Newton, optim's
    stopping rules); with a kernel, reweight per satellite at the solution and solve again until no
    weight changes by more than weight_tol. prior: (mean, Sigma) on the first epoch (a window's
    marginal prior). Returns (FgoResult, graph, weights, why) -- why says what ended the
    reweighting (None when it settled or without kernel)."""
    xtol, gtol = optim.tolerances(tol)
    weights = B.weights_at(X, first, last)
    why = None
    for it in range(max_reweight if B.robust else 1):
        G = B.graph(first, last, X, weights)
        if prior is not None:
            G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
        res = fgo.solve(G, X, method="gn", max_iter=max_iter, tol=0.0, rtol=0.0, xtol=xtol, gtol=gtol,
                        covariance=False, check_jacobian=check_jacobian and it == 0)
        X = res.x
        if not B.robust:
            break
        new = B.weights_at(X, first, last)
        change = max((float(np.max(np.abs(np.concatenate(new[k]) - np.concatenate(weights[k]))))
                      for k in new), default=0.0)
        weights = new
        if change <= weight_tol:
            break
    else:
        why = f"the weights per satellite still changed by {change:.2g} after {max_reweight} reweightings"
    if B.robust:
        G = B.graph(first, last, X, weights)
        if prior is not None:
            G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
    return res, G, weights, why


def rtk_fgo(meas: RtkMeasurements, config: RtkConfig | None = None, *, max_iter: int = 20, tol: float = 1e-10,
            check_jacobian: bool = True, **overrides) -> RtkResult:
    """Batch RTK factor graph over all epochs (see the module docstring); keyword overrides of RtkConfig.

    Solved by course_lib.fgo.solve (Gauss-Newton, course_lib.optim's scaled step and gradient tests
    to `tol`), reweighted per satellite with a kernel; converged=True only when the last solve
    converged and the weights settled, else the message says why. check_jacobian: the graph's
    Jacobian against finite differences before iterating (course_lib.fgo.check_graph_jacobian)."""
    cfg = replace(config or RtkConfig(), **overrides)
    optim.tolerances(tol)
    t_start = time.perf_counter()
    N = meas.n_epochs
    use, slips, arc, n_arc = arcs_of(meas, cfg)
    k0, p0 = start_epoch(meas, use)
    B = RtkGraph(meas, cfg, use, arc, k0, p0, accel_psd_ecef(p0, cfg.accel_psd_h_m2ps3, cfg.accel_psd_v_m2ps3))
    X0 = initial_states(meas, B, use, arc)
    res, G, weights, why = solve_reweighted(B, 0, N - 1, X0, max_iter=max_iter, tol=tol, check_jacobian=check_jacobian)
    X = res.x
    converged = res.converged and why is None
    status = res.status if why is None else Status.MAX_ITER
    msg = (f"{'converged' if converged else 'not converged'}: {res.message}"
           + (f"; {why}" if why else "") + f" ({res.iterations} Gauss-Newton steps in the last solve)")
    Sig = block_marginals(G, X.ravel())
    out = fix_batch(meas, cfg, B, use, arc, X, Sig, weights)
    return RtkResult(meas.t_s, *out[:8], slips, converged, status, msg, "fgo", float(res.cost), list(res.costs),
                     {**cfg.as_dict(), "mode": "batch", "n_ambiguities": n_arc}, time.perf_counter() - t_start, out[8])


def _segments(use, arc, eligible):
    """Runs of consecutive epochs over which the set of (arc, eligible) in use does not change."""
    keys = [tuple(sorted(zip(arc[k][use[k]].tolist(), eligible[k][use[k]].tolist()))) for k in range(use.shape[0])]
    out, s0 = [], 0
    for k in range(1, len(keys) + 1):
        if k == len(keys) or keys[k] != keys[s0]:
            out.append((s0, k - 1))
            s0 = k
    return out


def fix_batch(meas, cfg, B: RtkGraph, use, arc, X, Sig, weights):
    """Fix once per segment of unchanged arcs (module docstring); returns (x, cov, x_float, cov_float,
    fixed, ratio, n_dd, n_fixed, fix_status)."""
    N = meas.n_epochs
    lock = lock_counts(arc, whole_arc=True)
    elig = np.zeros(use.shape, bool)
    for k in range(N):
        idx = np.flatnonzero(use[k])
        elig[k, idx] = ar_eligible(meas, k, idx, lock[k, idx], cfg)
    x_f, cov_f = X[:, :6].copy(), Sig[:, :6, :6].copy()
    x_rep, cov = x_f.copy(), cov_f.copy()
    fixed, ratio = np.zeros(N, bool), np.full(N, np.nan)
    n_dd, n_fix = np.zeros(N, np.int64), np.zeros(N, np.int64)
    status = np.full(N, "no solution", dtype=object)

    def epoch(k, a_given=None):
        o = B.observation(k, X[k], weights.get(k))
        if o is None:
            x_rep[k] = x_f[k] = np.nan
            return None, None
        idx, obs, R, _ = o
        m = obs.n_dd
        phase = replace(obs, r=obs.r[:m], J_pos=obs.J_pos[:m], J_amb=obs.J_amb[:m], R=R[:m, :m])
        ia = 6 + B.slot_of[idx]
        given = None
        if a_given is not None:  # the segment's integers, per arc, as this epoch's DD rows
            N_arc = np.array([a_given.get(int(arc[k, s]), np.nan) for s in idx])
            ref_of_row = np.argmax(obs.D < 0, axis=1)
            given = N_arc[obs.others] - N_arc[ref_of_row]
        fv, x_rep[k], cov[k] = fix_epoch(phase, X[k, :6], Sig[k, :6, :6], X[k, ia], Sig[k][np.ix_(ia, ia)],
                                         Sig[k, :6][:, ia], cfg, elig[k, idx], a_fixed_given=given)
        n_dd[k], ratio[k], fixed[k], n_fix[k], status[k] = m, fv.ratio, fv.fixed, fv.n_fixed, fv.status
        return fv, (idx, obs)

    for s0, s1 in _segments(use, arc, elig):
        km = (s0 + s1) // 2
        fv, ctx = epoch(km)
        if fv is None or not fv.fixed:
            for k in range(s0, s1 + 1):
                if k != km:
                    epoch(k)  # not fixed at the middle: each epoch tries on its own
            continue
        idx, obs = ctx
        # the integers per arc, relative to the middle epoch's reference of each constellation
        ref_of_row = np.argmax(obs.D < 0, axis=1)
        a_given = {}
        for row in np.flatnonzero(np.isfinite(fv.a_fixed)):
            a_given[int(arc[km, idx[ref_of_row[row]]])] = 0.0
            a_given[int(arc[km, idx[obs.others[row]]])] = float(fv.a_fixed[row])
        for k in range(s0, s1 + 1):
            if k != km:
                epoch(k, a_given)
                ratio[k] = fv.ratio
    return x_rep, cov, x_f, cov_f, fixed, ratio, n_dd, n_fix, status.astype(str)
