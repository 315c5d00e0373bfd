"""RTK-EKF: rover position and velocity, with one SD ambiguity per satellite as states.

State x = [p (3), v (3), a_1 .. a_S] (ECEF [m], [m/s], SD ambiguities rover - base [cycles]).
The DD measurements see only differences a_s - a_ref, so carrying SD ambiguities (as RTKLIB does)
lets the reference satellite change from epoch to epoch with no re-mapping; the DD ambiguities
D a and their covariance D P_aa D^T are what LAMBDA fixes. A satellite's ambiguity is added (reset
to (SD phi - SD P / lambda), variance sigma_amb0_cyc^2) when its arc starts: a new satellite, one
that comes back, or a cycle slip; ambiguities of satellites not tracked are left untouched and
unused, i.e. dropped from the update.

    predict   x = F x, P = F P F^T + Q      (constant velocity, ambiguities a slow random walk)
    update    K = P H^T (H P H^T + R)^{-1}, x += -K r, P = (I - K H) P     (r = h(x) - z)
              with a kernel: R rebuilt from one weight per satellite (course_lib.rtk.robust_sd_weights)
    fix       LAMBDA on D a, validation (course_lib.rtk.fix_epoch), x_fixed = x - P_xa Q_a^{-1} (a_hat - a_check)
    hold      (hold=True) the validated DD integers fed back as measurements D a = a_check with
              variance hold_var_cyc2 (RTKLIB's VAR_HOLDAMB, 0.001 cycles^2)
"""
from __future__ import annotations

import time
from dataclasses import replace as _replace

import numpy as np

from ..kalman import white_acceleration_q
from ..optim import Status
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fixing import ar_eligible, dd_observation, fix_epoch, robust_sd_weights
from .fgo import slips_of
from .measurements import RtkMeasurements, dd_code_position, single_difference

__all__ = ["rtk_ekf"]


def _hold(x, P, D, a_fixed, ia, var_cyc2):
    """Fix-and-hold: the fixed DD ambiguities as measurements of D a with variance var_cyc2."""
    n = x.size
    Hh = np.zeros((D.shape[0], n))
    Hh[:, ia] = D
    Rh = np.eye(Hh.shape[0]) * var_cyc2
    Kh = np.linalg.solve(Hh @ P @ Hh.T + Rh, Hh @ P).T
    x = x - Kh @ (Hh @ x - a_fixed)
    P = (np.eye(n) - Kh @ Hh) @ P
    return x, 0.5 * (P + P.T)


def _start(meas, k, idx, x, P, cfg):
    """First state from the DD code solution of epoch k; returns the ECEF acceleration PSD, or None
    when epoch k cannot start the filter (fewer than 4 satellites)."""
    if idx.size < 4:
        return None
    try:
        p0 = dd_code_position(meas, k, idx)
    except ValueError:
        return None
    x[:3], x[3:6] = p0, 0.0
    P[:6, :6] = np.diag([cfg.sigma_pos0_m ** 2] * 3 + [cfg.sigma_vel0_mps ** 2] * 3)
    return accel_psd_ecef(p0, cfg.accel_psd_h_m2ps3, cfg.accel_psd_v_m2ps3)


_Q_CACHE: dict = {}


def _white_acceleration_q(dt: float, S_acc) -> np.ndarray:
    key = (round(dt, 9), S_acc.tobytes())
    if key not in _Q_CACHE:
        if len(_Q_CACHE) > 64:
            _Q_CACHE.clear()
        _Q_CACHE[key] = white_acceleration_q(dt, S_acc)
    return _Q_CACHE[key]


def _predict(x, P, dt, S_acc, amb_rw_cyc):
    """Constant-velocity prediction of [p, v] in place, ambiguities a random walk of amb_rw_cyc
    [cycles/sqrt(s)] (RTKLIB's prn[0]): x = F x, P = F P F^T + Q."""
    F = np.eye(6)
    F[0:3, 3:6] = np.eye(3) * dt
    x[:6] = F @ x[:6]
    P[:6, :] = F @ P[:6, :]
    P[:, :6] = P[:, :6] @ F.T
    P[:6, :6] += _white_acceleration_q(dt, S_acc)
    i = np.arange(6, x.size)
    P[i, i] += amb_rw_cyc ** 2 * dt


def _reset_arcs(meas, k, new, x, P, sigma_amb0_cyc):
    """(Re)initialise the SD ambiguities of new arcs from code minus phase, uncorrelated."""
    lam = meas.wavelength_m
    for s in new:
        j = 6 + s
        P[j, :] = 0.0
        P[:, j] = 0.0
        sd_phi = single_difference(meas.phase_rover_cyc[k, s], meas.phase_base_cyc[k, s])
        x[j] = sd_phi - single_difference(meas.pr_rover_m[k, s], meas.pr_base_m[k, s]) / lam[s]
        P[j, j] = sigma_amb0_cyc ** 2


def rtk_ekf(meas: RtkMeasurements, config: RtkConfig | None = None, **overrides) -> RtkResult:
    """Run the RTK-EKF over all epochs (see the module docstring); keyword overrides of RtkConfig.

    Epochs with fewer than 4 usable common satellites are predicted only (no update, no fix)."""
    from dataclasses import replace

    cfg = replace(config or RtkConfig(), **overrides)
    t_start = time.perf_counter()
    N, S = meas.n_epochs, meas.n_sv
    use = meas.usable(cfg.elevation_mask_deg)
    slips = slips_of(meas, cfg)
    loss = cfg.loss_fn
    n = 6 + S
    x = np.zeros(n)
    P = np.zeros((n, n))
    started = False
    out = {k: np.full((N, 6), np.nan) for k in ("x", "xf")}
    cov = np.full((N, 6, 6), np.nan)
    covf = np.full((N, 6, 6), np.nan)
    fixed = np.zeros(N, bool)
    ratio = np.full(N, np.nan)
    n_dd = np.zeros(N, np.int64)
    n_fix = np.zeros(N, np.int64)
    amb_ok = np.zeros(S, bool)
    lock = np.zeros(S, np.int64)
    status = np.full(N, "no solution", dtype=object)
    t = meas.t_s
    S_acc = None
    for k in range(N):
        idx_all = np.flatnonzero(use[k])
        if not started:
            S_acc = _start(meas, k, idx_all, x, P, cfg)
            started = S_acc is not None
            if not started:
                continue
        else:
            _predict(x, P, t[k] - t[k - 1], S_acc, cfg.amb_rw_cyc)
        new = idx_all[slips[k, idx_all] | ~amb_ok[idx_all]]
        _reset_arcs(meas, k, new, x, P, cfg.sigma_amb0_cyc)
        amb_ok[new] = True
        lock[new] = 0
        lock[idx_all] += 1
        idx = idx_all
        if idx.size >= 4:
            obs = dd_observation(meas, k, idx, x[:3], x[6 + idx], sigma_phase_m=cfg.sigma_phase_m,
                                 sigma_pr_m=cfg.sigma_pr_m)
            if obs.n_dd >= 3:
                H = np.zeros((obs.r.size, n))
                H[:, :3] = obs.J_pos
                H[:, 6 + idx] = obs.J_amb
                Sinn = H @ P @ H.T + obs.R
                R = obs.R if loss.name == "L2" else robust_sd_weights(obs, loss, S=Sinn)[0]
                Sinn = H @ P @ H.T + R
                K = np.linalg.solve(Sinn, H @ P).T
                x = x - K @ obs.r
                IKH = np.eye(n) - K @ H
                P = IKH @ P @ IKH.T + K @ R @ K.T  # Joseph form: stays symmetric positive semi-definite
                n_dd[k] = obs.n_dd
                out["xf"][k], covf[k] = x[:6], P[:6, :6]
                out["x"][k], cov[k] = x[:6], P[:6, :6]
                ia = 6 + idx
                post = _replace(dd_observation(meas, k, idx, x[:3], x[ia], sigma_phase_m=cfg.sigma_phase_m,
                                               sigma_pr_m=cfg.sigma_pr_m, use_code=False), R=R[:obs.n_dd, :obs.n_dd])
                fv, out["x"][k], cov[k] = fix_epoch(post, x[:6], P[:6, :6], x[ia], P[np.ix_(ia, ia)], P[:6][:, ia],
                                                    cfg, ar_eligible(meas, k, idx, lock[idx], cfg))
                ratio[k], fixed[k], n_fix[k], status[k] = fv.ratio, fv.fixed, fv.n_fixed, fv.status
                if fv.fixed and cfg.hold:
                    x, P = _hold(x, P, post.D[fv.rows], fv.a_fixed[fv.rows], ia, cfg.hold_var_cyc2)
    solved = np.isfinite(out["x"][:, 0])
    if solved.all():
        st, msg = Status.CONVERGED, f"every epoch updated ({N} epochs, fix rate {fixed.mean():.3f})"
    else:
        st = Status.TOO_FEW_MEASUREMENTS
        msg = f"{int((~solved).sum())} of {N} epochs had fewer than 4 common satellites (no update)"
    return RtkResult(t, out["x"], cov, out["xf"], covf, fixed, ratio, n_dd, n_fix, slips, bool(solved.all()), st,
                     msg, "ekf", None, None, {**cfg.as_dict(), "mode": "fix-and-hold" if cfg.hold else "continuous"},
                     time.perf_counter() - t_start, status.astype(str))
