"""The DD observation model shared by RTK-EKF and RTK-FGO, ambiguity fixing and the fixed solution.

One epoch's double differences (phase and code, metres), for the satellites `idx` in use, with the
single-difference (SD) ambiguities a (cycles) of those satellites:

    r_phi = D (SD rho(p) + lambda a) - D lambda SD phi         (residual r = h(x) - z)
    r_P   = D SD rho(p) - D SD P
    R     = blockdiag(D Sigma_phi D^T, D Sigma_P D^T),  Sigma = diag(2 sigma_el(el)^2)

Fixing: the DD ambiguities a_DD = D a and their covariance Q_a = D P_aa D^T go to LAMBDA; if the
ratio test passes, the state is conditioned on the integers:

    x_fixed = x - Q_xa Q_a^{-1} (a_hat - a_check),   P_fixed = P_xx - Q_xa Q_a^{-1} Q_ax.

Validation (fix_epoch), as RTKLIB and receivers do: a fix is accepted only if every test holds,
otherwise the epoch stays float and its status names the first test that failed:

    "gdop"          GDOP of the satellites in use <= max_gdop (RTKLIB's maxgdop, 30);
    "satellites"    at least min_ar_sats satellites eligible for AR: above the AR elevation mask and
                    locked (tracked without a slip) for at least min_lock_epochs epochs;
    "ratio"         LAMBDA's ratio test, second-best / best squared norm >= ratio_threshold (3);
    "failure rate"  (only with max_fail_rate) the bootstrapped failure rate of the float
                    ambiguities' covariance (course_lib.rtk.bootstrap_failure_rate) <= max_fail_rate;
    "chi-square"    the DD phase residuals with the integers fixed, T = r^T R^{-1} r, below the
                    chi-square quantile 1 - chi2_alpha with one degree of freedom per fixed DD.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ils import bootstrap_failure_rate, lambda_search
from .measurements import (RtkMeasurements, dd_covariance, dd_operator, reference_satellites, sd_ranges,
                           sigma_elevation_m, single_difference)

__all__ = ["DdObservation", "dd_observation", "AmbiguityFix", "fix_ambiguities", "conditioned_solution", "fix_state",
           "FixValidation", "fix_epoch", "gdop", "FIX_TESTS", "ar_eligible", "robust_sd_weights"]

FIX_TESTS = ("gdop", "satellites", "ratio", "failure rate", "chi-square")
"""The validation tests of fix_epoch, in the order they are applied (the status of a float epoch)."""


@dataclass
class DdObservation:
    """One epoch's DD model: r (2m,) residuals [phase rows, then code rows] [m], J_pos (2m, 3),
    J_amb (2m, n) with respect to the SD ambiguities of `idx` [m/cycle], R (2m, 2m) covariance,
    D (m, n) the DD operator, others (m,) the non-reference satellite of each row (indices into idx),
    ref {constellation: index into idx}."""

    r: np.ndarray
    J_pos: np.ndarray
    J_amb: np.ndarray
    R: np.ndarray
    D: np.ndarray
    others: np.ndarray
    ref: dict
    J_sd: np.ndarray | None = None
    system: np.ndarray | None = None
    sigma_sd_phase_m: np.ndarray | None = None
    sigma_sd_pr_m: np.ndarray | None = None

    @property
    def n_dd(self) -> int:
        return int(self.D.shape[0])


def dd_observation(meas: RtkMeasurements, k: int, idx, pos_ecef_m, sd_amb_cyc, *, sigma_phase_m: float,
                   sigma_pr_m: float, use_code: bool = True) -> DdObservation:
    """The DD phase (and code) model of epoch k at rover position pos_ecef_m, see the module docstring."""
    idx = np.asarray(idx, dtype=np.int64)
    ref = reference_satellites(meas.system[idx], meas.el_deg[k, idx])
    D, others = dd_operator(meas.system[idx], ref)
    lam = meas.wavelength_m[idx]
    h, J = sd_ranges(meas, k, idx, pos_ecef_m)
    sd_phi_m = lam * single_difference(meas.phase_rover_cyc[k, idx], meas.phase_base_cyc[k, idx])
    sd_pr = single_difference(meas.pr_rover_m[k, idx], meas.pr_base_m[k, idx])
    el = meas.el_deg[k, idx]
    s_phi = np.sqrt(2.0) * sigma_elevation_m(sigma_phase_m, el)
    r_phi = D @ (h + lam * np.asarray(sd_amb_cyc, dtype=float) - sd_phi_m)
    J_amb_phi = D * lam[None, :]
    R_phi = dd_covariance(D, s_phi)
    if not use_code:
        return DdObservation(r_phi, D @ J, J_amb_phi, R_phi, D, others, ref, J, meas.system[idx], s_phi)
    s_pr = np.sqrt(2.0) * sigma_elevation_m(sigma_pr_m, el)
    m = D.shape[0]
    R = np.zeros((2 * m, 2 * m))
    R[:m, :m] = R_phi
    R[m:, m:] = dd_covariance(D, s_pr)
    return DdObservation(np.concatenate([r_phi, D @ (h - sd_pr)]), np.vstack([D @ J, D @ J]),
                         np.vstack([J_amb_phi, np.zeros_like(J_amb_phi)]), R, D, others, ref, J, meas.system[idx], s_phi, s_pr)


def robust_sd_weights(obs: DdObservation, loss, *, S=None, iterations: int = 5, tol: float = 1e-6):
    """Robust weights per satellite (per single difference), and the DD covariance rebuilt from them.

    A DD row mixes two satellites, so a kernel on whitened DD rows blames the reference satellite's
    error on every row, and the answer depends on which satellite is the reference and in which
    order the rows are whitened. Instead each satellite's own SD residual is estimated from the
    DDs, in the metric of the SD covariance Sigma_w = diag(sigma_s^2 / w_s):

        e = Sigma_w D^T (D Sigma_w D^T + S_x)^{-1} r,   u_s = e_s / sigma_s,   w_s = loss.weight(u_s)

    (S_x: the state's part of the innovation covariance, for the EKF; 0 for a graph, whose r is
    the residual at the current estimate), iterated to a fixed point, and the DD covariance is
    D Sigma_w D^T. e depends on D only through its row space: it is the same for any reference
    satellite and any order of the satellites. Phase and code rows are weighted separately.

    obs: the DD model (dd_observation); loss: a course_lib.robust.Loss; S: innovation covariance
    of obs's rows (EKF) or None. Returns (R_w (rows, rows), weights [(n,) phase, (n,) code], u: the
    standardized SD residuals [phase, code] at the final weights)."""
    m = obs.n_dd
    D = obs.D
    blocks = [(slice(0, m), obs.sigma_sd_phase_m)]
    if obs.r.size == 2 * m:
        blocks.append((slice(m, 2 * m), obs.sigma_sd_pr_m))
    R = np.array(obs.R, dtype=float)
    weights, us = [], []
    for sl, sig in blocks:
        r = obs.r[sl]
        S_x = 0.0 if S is None else np.asarray(S)[sl, sl] - obs.R[sl, sl]
        w = np.ones(sig.size)
        for _ in range(iterations):
            var = sig ** 2 / w
            e = var * (D.T @ np.linalg.solve((D * var) @ D.T + S_x, r))
            u = e / sig
            w_new = np.clip(loss.weight(u), 1e-6, 1.0)
            done = np.max(np.abs(w_new - w)) <= tol
            w = w_new
            if done:
                break
        R[sl, sl] = dd_covariance(D, sig / np.sqrt(w))
        weights.append(w)
        us.append(u)
    return R, weights, us


@dataclass
class AmbiguityFix:
    """Outcome of fixing: fixed (bool), a_fixed (n,) integers where used (NaN elsewhere), used (n,)
    bool (which ambiguities were fixed: all of them unless partial fixing dropped some), ratio of
    the last test, n_fixed, fail_rate: the bootstrapped failure rate of the set last tried."""

    fixed: bool
    a_fixed: np.ndarray
    used: np.ndarray
    ratio: float
    n_fixed: int
    fail_rate: float = float("nan")


def fix_ambiguities(a_float, Q_a, *, ratio_threshold: float = 3.0, partial: bool = False, drop_order=None,
                    min_fixed: int = 4) -> AmbiguityFix:
    """LAMBDA + ratio test on the DD ambiguities a_float (n,) [cycles] with covariance Q_a (n, n).

    partial=True: when the full set fails the ratio test, drop ambiguities one by one in
    `drop_order` (indices, first dropped first; default: largest variance first) and try again
    while at least `min_fixed` remain."""
    a = np.asarray(a_float, dtype=float)
    Q = np.asarray(Q_a, dtype=float)
    n = a.size
    keep = np.ones(n, bool)
    order = list(np.argsort(-np.diag(Q)) if drop_order is None else drop_order)
    ratio, fail = 0.0, float("nan")
    while keep.sum() >= max(1, min(min_fixed, n)):
        sub = np.flatnonzero(keep)
        res = lambda_search(a[sub], Q[np.ix_(sub, sub)], candidates=2)
        ratio, fail = res.ratio, bootstrap_failure_rate(res.d)
        if ratio >= ratio_threshold:
            out = np.full(n, np.nan)
            out[sub] = res.best
            return AmbiguityFix(True, out, keep.copy(), ratio, int(sub.size), fail)
        if not partial or not order:
            break
        keep[order.pop(0)] = False
    return AmbiguityFix(False, np.full(n, np.nan), np.zeros(n, bool), ratio, 0, fail)


def conditioned_solution(x, P_xa, Q_a, a_float, a_fixed, P_xx=None):
    """x conditioned on the integers: x - P_xa Q_a^{-1} (a_float - a_fixed), and (if P_xx is given)
    its covariance P_xx - P_xa Q_a^{-1} P_ax."""
    G = np.linalg.solve(Q_a, np.asarray(P_xa).T).T
    xf = np.asarray(x) - G @ (np.asarray(a_float) - np.asarray(a_fixed))
    if P_xx is None:
        return xf
    return xf, np.asarray(P_xx) - G @ np.asarray(P_xa).T


def fix_state(x, P_xx, a_sd, P_aa, P_xa, D, *, ratio_threshold: float = 3.0, partial: bool = False):
    """Fix one epoch: DD ambiguities a_hat = D a_sd, Q_a = D P_aa D^T, P_x,a_DD = P_xa D^T, LAMBDA
    and the ratio test (fix_ambiguities), and if they pass the state conditioned on the integers.

    x (6,), P_xx (6, 6): float state and covariance; a_sd (n,), P_aa (n, n), P_xa (6, n): the SD
    ambiguities of the satellites in use, their covariance and cross-covariance; D (m, n).
    Returns (AmbiguityFix, x_fixed, P_fixed): x and P_xx unchanged when not fixed."""
    a_hat = D @ np.asarray(a_sd, dtype=float)
    Q_a = D @ P_aa @ D.T
    Q_a = 0.5 * (Q_a + Q_a.T)
    P_xa_dd = P_xa @ D.T
    fr = fix_ambiguities(a_hat, Q_a, ratio_threshold=ratio_threshold, partial=partial)
    if not fr.fixed:
        return fr, np.asarray(x, dtype=float), np.asarray(P_xx, dtype=float)
    u = fr.used
    xf, Pf = conditioned_solution(x, P_xa_dd[:, u], Q_a[np.ix_(u, u)], a_hat[u], fr.a_fixed[u], P_xx)
    return fr, xf, Pf


def gdop(J_sd, system) -> float:
    """Geometric dilution of precision of the satellites in use: sqrt(trace((H^T H)^{-1})) with
    H = [line-of-sight rows (m, 3), one receiver-clock column per constellation] (the undifferenced
    geometry, as RTKLIB's maxgdop test). inf when H^T H is singular (too few satellites)."""
    J = np.asarray(J_sd, dtype=float)
    sys_ = np.asarray(system)
    H = np.hstack([J, (sys_[:, None] == np.unique(sys_)[None, :]).astype(float)])
    if H.shape[0] < H.shape[1]:
        return float("inf")
    try:
        return float(np.sqrt(np.trace(np.linalg.inv(H.T @ H))))
    except np.linalg.LinAlgError:
        return float("inf")


@dataclass
class FixValidation:
    """One epoch's fix and its validation: fixed (all tests held), status ("fixed" or the first
    test of FIX_TESTS that failed), ratio, n_fixed, gdop, chi2 (T of the fixed DD residuals) and
    chi2_limit, fail_rate (bootstrapped failure rate of the ambiguities tried), n_eligible (DD
    ambiguities eligible for AR)."""

    fixed: bool
    status: str
    ratio: float = float("nan")
    n_fixed: int = 0
    gdop: float = float("nan")
    chi2: float = float("nan")
    chi2_limit: float = float("nan")
    fail_rate: float = float("nan")
    n_eligible: int = 0
    a_fixed: np.ndarray | None = None
    rows: np.ndarray | None = None


def fix_epoch(obs: DdObservation, x, P_xx, a_sd, P_aa, P_xa, cfg, eligible=None, *, a_fixed_given=None):
    """Fix one epoch and validate the fix (module docstring); obs: the DD model at the float
    solution (its R as used, robust weights included); x (6,), P_xx (6, 6) the float state;
    a_sd (n,), P_aa (n, n), P_xa (6, n) the SD ambiguities of the satellites of obs; cfg: an
    RtkConfig; eligible (n,) bool: satellites that may enter AR (locked long enough, above the AR
    mask; default all). a_fixed_given (m,): the DD integers of obs's rows decided elsewhere (NaN:
    not fixed), as the batch graph fixes once per set of arcs: the LAMBDA search is skipped, the
    other tests run.

    Returns (FixValidation, x_fixed, P_fixed); x, P_xx unchanged unless the fix is accepted."""
    from scipy.stats import chi2 as chi2_dist

    x = np.asarray(x, dtype=float)
    P_xx = np.asarray(P_xx, dtype=float)
    n = obs.D.shape[1]
    eligible = np.ones(n, bool) if eligible is None else np.asarray(eligible, bool)
    g = gdop(obs.J_sd, obs.system) if obs.J_sd is not None else float("nan")
    if g > cfg.max_gdop:
        return FixValidation(False, "gdop", gdop=g), x, P_xx
    D = obs.D
    m = obs.n_dd
    ref_of_row = np.argmax(D < 0, axis=1)
    rows = eligible[obs.others] & eligible[ref_of_row]
    if a_fixed_given is not None:
        a_given = np.asarray(a_fixed_given, dtype=float)
        rows &= np.isfinite(a_given)
    n_el = int(rows.sum())
    if n_el < max(1, cfg.min_ar_sats - 1):
        return FixValidation(False, "satellites", gdop=g, n_eligible=n_el), x, P_xx
    Dr = D[rows]
    a_hat = Dr @ np.asarray(a_sd, dtype=float)
    Q_a = Dr @ P_aa @ Dr.T
    Q_a = 0.5 * (Q_a + Q_a.T)
    P_xa_dd = P_xa @ Dr.T
    if a_fixed_given is None:
        fr = fix_ambiguities(a_hat, Q_a, ratio_threshold=cfg.ratio_threshold, partial=cfg.partial,
                             min_fixed=max(1, cfg.min_ar_sats - 1))
    else:
        fr = AmbiguityFix(True, a_given[rows], np.ones(n_el, bool), np.inf, n_el)
    out = dict(ratio=fr.ratio, gdop=g, fail_rate=fr.fail_rate, n_eligible=n_el)
    if not fr.fixed:
        return FixValidation(False, "ratio", **out), x, P_xx
    if cfg.max_fail_rate is not None and not fr.fail_rate <= cfg.max_fail_rate:
        return FixValidation(False, "failure rate", **out), x, P_xx
    u = fr.used
    xf, Pf = conditioned_solution(x, P_xa_dd[:, u], Q_a[np.ix_(u, u)], a_hat[u], fr.a_fixed[u], P_xx)
    # DD phase residuals with the integers in: r = r_float + J_pos dp + lambda (a_check - a_hat)
    i_rows = np.flatnonzero(rows)[u]
    lam = obs.J_amb[i_rows, obs.others[i_rows]]
    r = obs.r[i_rows] + obs.J_pos[i_rows] @ (xf[:3] - x[:3]) + lam * (fr.a_fixed[u] - a_hat[u])
    R = obs.R[np.ix_(i_rows, i_rows)]
    T = float(r @ np.linalg.solve(R, r))
    limit = float(chi2_dist.ppf(1.0 - cfg.chi2_alpha, i_rows.size))
    out.update(chi2=T, chi2_limit=limit, n_fixed=int(u.sum()))
    if T > limit:
        return FixValidation(False, "chi-square", **out), x, P_xx
    a_full = np.full(m, np.nan)
    a_full[i_rows] = fr.a_fixed[u]
    return FixValidation(True, "fixed", a_fixed=a_full, rows=np.isfinite(a_full), **out), xf, Pf


def ar_eligible(meas: RtkMeasurements, k: int, idx, lock_epochs, cfg) -> np.ndarray:
    """(len(idx),) bool: satellites idx of epoch k that may enter ambiguity resolution: locked for
    at least cfg.min_lock_epochs epochs (lock_epochs (len(idx),)) and above cfg.ar_elevation_mask_deg."""
    idx = np.asarray(idx, dtype=np.int64)
    return (np.asarray(lock_epochs) >= cfg.min_lock_epochs) & (meas.el_deg[k, idx] >= cfg.ar_elevation_mask_deg)
