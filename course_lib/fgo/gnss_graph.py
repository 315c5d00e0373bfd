"""GNSS factor graphs: the configuration shared with the EKF, the initial guess, the tightly
coupled graph and its batch solution, and the GNSS/INS graph (course_lib.fgo, floor 2b).
Derived in notebooks/12_factor_graphs.ipynb; compared with the EKF in notebooks/13_ekf_vs_fgo.ipynb.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import gnss, process
from .._validate import as_array, positive
from ..process import GnssMotionModel
from .graph import FactorGraph
from .layout import FgoError, StateLayout
from .solve import FgoResult, solve

__all__ = ["ROBUST_CONFIG", "GnssFgoConfig", "accel_psd_ecef", "initial_states", "clock_jumps",
           "build_gnss_graph", "solve_gnss", "imu_increments", "solve_gnss_ins"]


ROBUST_CONFIG = dict(loss="cauchy", loss_k=2.3849)
"""The robust kernel of the EKF-vs-FGO comparison: Cauchy on the pseudorange factors (started from L2)."""


@dataclass(frozen=True)
class GnssFgoConfig(GnssMotionModel):
    """Factors and noise of a GNSS factor graph: a process.GnssMotionModel (the very fields the
    EKF reads: accel_psd_h_m2ps3, accel_psd_v_m2ps3, clock_bias_psd_m2ps, clock_drift_psd_m2ps3,
    isb_psd_m2ps, sigma_pr_m, sigma_prr_mps, loss, loss_k) plus the graph's own choices:

    motion: 'cv' constant-velocity factors (state with velocity), 'doppler_velocity' the
      GraphGNSSLib between-factor p_{k+1} - p_k = dt v_dop (state without velocity; v_dop from
      gnss.velocity_ls), or None (epochs tied only by the clock).
    use_doppler: pseudorange-rate factors (needs velocity in the state, i.e. motion='cv').
    clock: False leaves the clock factors out.
    loss / loss_k: robust kernel on the pseudorange factors (and on the pseudorange-rate factors
      when robust_doppler).
    sigma_vel_mps: 1-sigma of the Doppler velocity in the 'doppler_velocity' motion factor.
    clock_jump_m: a change of the initial clock bias between epochs larger than this (beyond
      dt * drift) is taken as a receiver clock jump: the bias continuity is cut there.
    The same object configures the EKF: kalman.gnss_ekf(meas, config) reads its GnssMotionModel part.
    """

    motion: str | None = "cv"
    use_doppler: bool = True
    clock: bool = True
    robust_doppler: bool = False
    sigma_vel_mps: float = 0.3
    clock_jump_m: float = 1000.0

    def __post_init__(self):
        super().__post_init__()
        if self.motion not in ("cv", "doppler_velocity", None):
            raise ValueError(f"motion must be 'cv', 'doppler_velocity' or None, got {self.motion!r}")
        if self.use_doppler and self.motion != "cv":
            raise ValueError("use_doppler (pseudorange-rate factors) needs motion='cv' (velocity states)")
        for name in ("sigma_vel_mps", "clock_jump_m"):
            positive(name, getattr(self, name))

    def layout(self, meas: gnss.GnssMeasurements) -> StateLayout:
        return StateLayout.for_measurements(meas, velocity=self.motion == "cv",
                                            drift=self.clock or self.use_doppler)


def accel_psd_ecef(config: GnssMotionModel, pos_ecef_m) -> np.ndarray:
    """config's white-acceleration PSD rotated to ECEF at pos_ecef_m (process.accel_psd_ecef)."""
    return config.accel_psd_ecef(pos_ecef_m)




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
    Without any solvable epoch the guess is the Earth's centre with zero clock (Gauss-Newton converges from there for
    pseudoranges, more slowly). Any other error (a renamed attribute, a bug) propagates."""
    if not isinstance(meas, gnss.GnssMeasurements):
        raise TypeError(f"meas must be a GnssMeasurements, got {type(meas).__name__}")
    N, t = meas.n_epochs, meas.t_s
    X = np.zeros((N, layout.nx))
    w = gnss.wls(meas)            # never raises for an unsolvable epoch: it marks it (w.ok)
    pos = _fill_nan(t, np.where(w.ok[:, None], w.pos_ecef_m, np.nan))
    if pos is None:
        return X
    b = np.asarray(w.clock_bias_m, dtype=float).reshape(N, -1)
    bias = _fill_nan(t, np.where(w.ok[:, None], b, np.nan)) if b.shape[1] == layout.n_sys else None
    X[:, 0:3] = pos
    if bias is not None:
        X[:, layout.bias] = bias
    vel = drift = None
    if layout.velocity or layout.drift:
        v = gnss.velocity_ls(meas, pos)   # NaN where an epoch has too few rates
        vel = _fill_nan(t, v.vel_ecef_mps)
        if vel is not None:
            drift = _fill_nan(t, np.asarray(v.clock_drift_mps, dtype=float).reshape(N, 1))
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


def clock_jumps(t, X0, layout, threshold_m) -> np.ndarray:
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
        G.add_constant_velocity(meas.t_s, config.accel_psd_ecef(X0[0, 0:3] if np.any(X0[0, 0:3]) else
                                                          np.array([6378137.0, 0, 0])))
    elif N > 1 and config.motion == "doppler_velocity":
        v = vel_doppler_ecef_mps
        if v is None:
            v = gnss.velocity_ls(meas, X0[:, 0:3]).vel_ecef_mps
        v = np.asarray(v, dtype=float)
        ok = np.flatnonzero(np.all(np.isfinite(v[:-1]), axis=1))
        G.add_doppler_velocity(meas.t_s, v, config.sigma_vel_mps, epochs=ok)
    if N > 1 and config.clock:
        jumps = clock_jumps(meas.t_s, X0, layout, config.clock_jump_m)
        G.add_clock(meas.t_s, config.clock_bias_psd_m2ps, config.clock_drift_psd_m2ps3, isb_psd_m2ps=config.isb_psd_m2ps,
                    break_bias_after=jumps)
    seen = np.isin(np.asarray(layout.systems), meas.system[np.isfinite(meas.pr_m)])
    if not seen.all():
        idx = np.asarray(layout.indices("bias"))[~seen]
        G.add_prior(0, idx, X0[0, idx], weak_prior_m, name="weak clock prior")
    return G, X0


def _require_pseudoranges(meas):
    """FgoError (too few measurements, as the EKF's status says) when no pseudorange is given:
    Doppler, motion and clock factors alone leave the positions unobservable."""
    if isinstance(meas, gnss.GnssMeasurements) and not np.isfinite(meas.pr_m).any():
        raise FgoError(f"too few measurements: none of the {meas.n_rows} rows of the {meas.n_epochs} epochs has a "
                       "pseudorange (pr_m is all NaN), so the positions are not observable (the EKF ends with "
                       "status too_few_measurements on the same data)")


def solve_gnss(meas: gnss.GnssMeasurements, config: GnssFgoConfig | None = None, *, method: str = "lm",
               x0=None, max_iter: int = 100, start_from_l2: bool = True, vel_doppler_ecef_mps=None,
               **kw) -> FgoResult:
    """Batch GNSS FGO: build_gnss_graph then solve (all epochs at once: a smoother, not a filter).

    x0 (N, nx): initial states (default: initial_states, i.e. WLS). A robust config is started from
    the L2 solution (start_from_l2): Cauchy / Geman-McClure from a poor start lose inliers too.
    vel_doppler_ecef_mps: the velocities of motion='doppler_velocity' (see build_gnss_graph).
    The result carries the graph (result.graph)."""
    config = config or GnssFgoConfig()
    _require_pseudoranges(meas)
    G, X0 = build_gnss_graph(meas, config, x0=x0, vel_doppler_ecef_mps=vel_doppler_ecef_mps)
    if config.loss is not None and start_from_l2:
        cfg2 = config.replace(loss=None)
        G2, _ = build_gnss_graph(meas, cfg2, x0=X0, vel_doppler_ecef_mps=vel_doppler_ecef_mps)
        X0 = solve(G2, X0, method=method, max_iter=max_iter, covariance=False).x
    res = solve(G, X0, method=method, max_iter=max_iter, **kw)
    res.graph = G
    return res


# ---- GNSS/INS --------------------------------------------------------------------------------------

def imu_increments(imu_meas, t_s, att_rpy_rad, b_accel_mps2, b_gyro_radps, origin_lla):
    """Mechanized increments between GNSS epochs: (dp_ecef_m, dv_ecef_mps), each (N-1, 3).

    From epoch k to k+1 the strapdown INS of course_lib.ins (flat Earth, ENU at origin_lla) runs
    from p = v = 0 with the attitude att_rpy_rad[k] and the IMU corrected by the biases b_accel[k],
    b_gyro[k] (e.g. the estimates of the closed-loop GNSS/INS filter), trapezoidal samples as in
    ins.mechanize; the ENU increments are rotated to ECEF. imu_meas: ins.ImuMeasurements whose
    samples include every GNSS epoch t_s (N,)."""
    from .. import geodesy, ins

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
    _require_pseudoranges(meas)
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else as_array("x0", x0, shape=(meas.n_epochs, layout.nx))
    psd = np.asarray(imu_psd_enu_m2ps3, dtype=float)
    if psd.shape != (3,) or psd[0] != psd[1]:
        raise ValueError(f"imu_psd_enu_m2ps3 must be (E, N, U) with E = N (horizontal, vertical), got {imu_psd_enu_m2ps3!r}")
    S = process.accel_psd_ecef(X0[0, 0:3], psd[0], psd[2])

    def graph(loss):
        G = FactorGraph(meas.n_epochs, layout)
        G.add_pseudorange(meas, loss=loss)
        G.add_pseudorange_rate(meas, loss=loss if config.robust_doppler else None)
        G.add_imu(meas.t_s, dp_ecef_m, dv_ecef_mps, S)
        G.add_clock(meas.t_s, config.clock_bias_psd_m2ps, config.clock_drift_psd_m2ps3, isb_psd_m2ps=config.isb_psd_m2ps,
                    break_bias_after=clock_jumps(meas.t_s, X0, layout, config.clock_jump_m))
        return G

    if config.loss is not None:
        X0 = solve(graph(None), X0, covariance=False).x
    G = graph(config.loss_fn())
    res = solve(G, X0, **kw)
    res.graph = G
    return res
