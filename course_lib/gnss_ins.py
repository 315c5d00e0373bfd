"""GNSS/INS integration on course_lib.kalman.KalmanFilter, loosely and tightly coupled (floor 2b, estimators).

Derived in notebooks/11_ins_and_gnss_ins.ipynb. "Loosely coupled": the GNSS receiver's own
position fixes (course_lib.gnss.wls, one per epoch, rotated into the local ENU frame with their
covariance) are the measurements; the INS is course_lib.ins.propagate, by default the local-level
mechanization on the rotating Earth (ENU; Earth rate, transport rate, Coriolis, normal gravity),
with no lever arm between antenna and IMU.

Open loop (the lecture's first form): state x = [p (3), v (3)] (ENU m, m/s). A free-running INS,
never corrected, supplies the increments between GNSS epochs as control input:

    x_k = F x_{k-1} + u_k,   F = [[I, dt I], [0, I]],
    u_k = [dp_INS - v_INS,k-1 dt,  dv_INS]        (what the INS accelerations add over dt)
    Q = white-acceleration noise (kalman.white_acceleration_q) of PSD accel_psd_m2ps3,
    z_k = p_GNSS = [I 0] x + v,  R = Sigma_pos of WLS.

The INS errors (attitude drift, biases) are not estimated, so the increments get worse with time.

Closed loop (error state, fed back): 15 error states (estimate minus truth)
    dx = [dp (3), dv (3), dpsi (3) attitude error in ENU, db_a (3), db_g (3)],
    with R_hat = (I + [dpsi]x) R. From the IMU model f_hat = f - db_a, w_hat = w - db_g:

    dp' = dv
    dv' = -[f_n]x dpsi - R_hat db_a - R_hat n_a          (f_n = R_hat f_hat)
    dpsi' = -R_hat db_g - R_hat n_g
    db_a' = w_ba,  db_g' = w_bg     (random walks of density Imu.accel_bias_rw / gyro_bias_rw: the
                                     turn-on bias is constant, the Gauss-Markov part and the rate
                                     random walk of course_lib.imu wander)

(the flat-Earth model, error_state_matrix; under the round-Earth mechanization F is Groves'
local-level model of course_lib.ins_error_model, which adds the Earth rate, transport rate,
Coriolis and gravity terms) discretised every 1/cov_rate_hz seconds as Phi = I + F dt + (F dt)^2/2, Q = G Qc G^T dt with the
IMU's noise densities. At each GNSS epoch: z = p_INS - p_GNSS = [I 0 0 0 0] dx + v, update, then
feedback: p -= dp, v -= dv, R <- exp(-[dpsi]x) R, b_hat -= db (the estimated biases are
subtracted from the raw IMU data from then on) and dx is reset to zero. The IMU is corrected with
the bias estimates at every step, which is what keeps its errors small.

Tightly coupled (tightly_coupled): the same 15 error states plus the receiver clock errors, updated
by every pseudorange and Doppler row through the models of course_lib.gnss (r = h(x_INS) - z,
H = dr/d(dx)): no WLS fix is needed, so one or two satellites still correct the INS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import geodesy, gnss, ins, kalman
from ._validate import as_array, positive
from .ins_error_model import error_state_matrix_earth


@dataclass
class GnssFixes:
    """GNSS fixes in the local ENU frame: t_s (N,), pos_enu_m (N, 3) (NaN = no fix), Sigma_enu_m2
    (N, 3, 3), origin_lla; optional Doppler velocities vel_enu_mps (N, 3) and Sigma_vel_enu (N, 3, 3)."""

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    Sigma_enu_m2: np.ndarray
    origin_lla: tuple
    vel_enu_mps: np.ndarray | None = None
    Sigma_vel_enu: np.ndarray | None = None

    @property
    def available(self) -> np.ndarray:
        return np.all(np.isfinite(self.pos_enu_m), axis=1)

    @property
    def vel_available(self) -> np.ndarray:
        if self.vel_enu_mps is None:
            return np.zeros(self.t_s.shape[0], bool)
        return np.all(np.isfinite(self.vel_enu_mps), axis=1) & np.all(
            np.isfinite(self.Sigma_vel_enu.reshape(self.t_s.shape[0], -1)), axis=1)


def in_outage(t_s, outage) -> np.ndarray:
    """Boolean mask of the times inside an outage window (start_s, end_s) [s] (start <= t < end)."""
    t = np.asarray(t_s, dtype=float)
    if outage is None:
        return np.zeros(t.shape, bool)
    start, end = (float(o) for o in outage)
    if not end > start:
        raise ValueError(f"outage must be (start_s, end_s) with end > start, got {outage!r}")
    return (t >= start) & (t < end)


def with_outage(meas: gnss.GnssMeasurements, outage) -> gnss.GnssMeasurements:
    """A copy of the measurements with the pseudoranges and rates of the epochs inside `outage`
    (start_s, end_s) set to NaN (missing): every GNSS estimator then has nothing to use there."""
    out = meas.copy()
    rows = in_outage(meas.t_s, outage)[meas.epoch]
    out.pr_m[rows] = np.nan
    out.prr_mps[rows] = np.nan
    return out


def gnss_fixes(meas: gnss.GnssMeasurements, origin_lla, *, outage=None, wls_result=None,
               covariance: str = "a_posteriori", velocity: bool = True, **wls_kw) -> GnssFixes:
    """WLS fixes (course_lib.gnss.wls) of every epoch, in ENU at origin_lla, NaN inside `outage`.

    Sigma_enu = s0^2 C Sigma_ecef C^T with C = R_enu_ecef of the origin and, for
    covariance="a_posteriori", s0^2 = max(1, sum (r_i / sigma_pr_i)^2 / (m - n)) the epoch's a
    posteriori variance factor (m rows used, n = 3 + systems unknowns): where NLOS signals make the
    residuals larger than sigma_pr says, the fix is trusted less ("formal": s0 = 1). A precomputed
    wls_result of the same measurements (sigma weighting) may be passed to save the solve.
    velocity: also the Doppler velocities of course_lib.gnss.velocity_ls at the WLS positions.
    """
    if covariance not in ("a_posteriori", "formal"):
        raise ValueError(f"covariance must be 'a_posteriori' or 'formal', got {covariance!r}")
    w = gnss.wls(meas, **wls_kw) if wls_result is None else wls_result
    pos = geodesy.ecef_to_enu(np.where(np.isfinite(w.pos_ecef_m), w.pos_ecef_m, 0.0), origin_lla)
    C = geodesy.rot_enu_ecef(origin_lla[0], origin_lla[1])
    Sigma = np.einsum("ij,njk,lk->nil", C, w.Sigma_pos, C)
    if covariance == "a_posteriori":
        used = np.isfinite(w.residuals_m)
        chi2 = np.bincount(meas.epoch[used], (w.residuals_m[used] / meas.sigma_pr_m[used]) ** 2,
                           minlength=meas.n_epochs)
        dof = np.bincount(meas.epoch[used], minlength=meas.n_epochs) - 3 - w.clock_bias_m.shape[1]
        s02 = np.where(dof > 0, chi2 / np.maximum(dof, 1), 1.0)
        Sigma = Sigma * np.maximum(s02, 1.0)[:, None, None]
    bad = ~np.all(np.isfinite(w.pos_ecef_m), axis=1) | in_outage(meas.t_s, outage)
    bad |= ~np.all(np.isfinite(Sigma.reshape(len(bad), -1)), axis=1)
    pos[bad] = np.nan
    vel = Sigma_v = None
    if velocity:
        v = gnss.velocity_ls(meas, w.pos_ecef_m)
        vel = v.vel_ecef_mps @ C.T
        Sigma_v = np.einsum("ij,njk,lk->nil", C, v.Sigma_vel, C)
        vel[bad] = np.nan
    return GnssFixes(t_s=np.asarray(meas.t_s, dtype=float).copy(), pos_enu_m=pos, Sigma_enu_m2=Sigma,
                     origin_lla=tuple(origin_lla), vel_enu_mps=vel, Sigma_vel_enu=Sigma_v)


@dataclass
class GnssInsResult:
    """Filter output at the GNSS epochs (after the update where there was a fix).

    t_s (N,); pos_enu_m, vel_enu_mps (N, 3); att_rpy_rad (N, 3) (closed loop: corrected; open loop:
    the free INS); b_accel_mps2, b_gyro_radps (N, 3) bias estimates (zeros in open loop); P (N, n, n)
    covariance (n = 6 open, 15 closed, error state); updated (N,) bool (a fix was used); nis (N,);
    mode "open" or "closed"; origin_lla.
    """

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    att_rpy_rad: np.ndarray
    b_accel_mps2: np.ndarray
    b_gyro_radps: np.ndarray
    P: np.ndarray
    updated: np.ndarray
    nis: np.ndarray
    mode: str
    origin_lla: tuple
    config: dict = field(default_factory=dict)

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return geodesy.enu_to_ecef(self.pos_enu_m, self.origin_lla)

    @property
    def x(self) -> np.ndarray:
        """The state view (N, 15): pos_enu_m, vel_enu_mps, att_rpy_rad, b_accel_mps2, b_gyro_radps."""
        return np.hstack([self.pos_enu_m, self.vel_enu_mps, self.att_rpy_rad, self.b_accel_mps2, self.b_gyro_radps])

    @property
    def cov(self) -> np.ndarray:
        """Covariance of the filter's (error) state (N, n, n): P (n = 6 open loop, 15 closed loop)."""
        return self.P


def _epoch_indices(imu_t_s, gnss_t_s) -> np.ndarray:
    """Index of the IMU sample at each GNSS epoch (they must coincide to 1 microsecond)."""
    t_imu = np.asarray(imu_t_s, dtype=float)
    t_g = np.asarray(gnss_t_s, dtype=float)
    idx = np.clip(np.searchsorted(t_imu, t_g - 1e-6), 0, t_imu.size - 1)
    bad = np.abs(t_imu[idx] - t_g) > 1e-6
    if np.any(bad):
        k = int(np.argmax(bad))
        raise ValueError(f"GNSS epoch {k} (t = {t_g[k]:.6f} s) has no IMU sample at the same time: the IMU "
                         f"stream must cover [{t_g[0]:.3f}, {t_g[-1]:.3f}] s on a grid containing every epoch")
    if idx[0] != 0 and abs(t_imu[0] - t_g[0]) > 1e-6:
        raise ValueError("the IMU stream must start at the first GNSS epoch (the initial state's time)")
    return idx


def _check_inputs(imu_meas, fixes: GnssFixes):
    if not isinstance(imu_meas, ins.ImuMeasurements):
        raise TypeError(f"imu_meas must be a course_lib.ins.ImuMeasurements, got {type(imu_meas).__name__}")
    if not isinstance(fixes, GnssFixes):
        raise TypeError(f"fixes must be course_lib.gnss_ins.GnssFixes (see gnss_fixes), got {type(fixes).__name__}")
    as_array("fixes.pos_enu_m", fixes.pos_enu_m, shape=(fixes.t_s.shape[0], 3), finite=False)
    return _epoch_indices(imu_meas.t_s, fixes.t_s)


def open_loop(imu_meas: ins.ImuMeasurements, fixes: GnssFixes, initial: ins.NavState, *,
              accel_psd_m2ps3: float = 0.5, sigma_pos0_m: float = 10.0, sigma_vel0_mps: float = 0.5,
              use_velocity: bool = True, gate_probability: float | None = None,
              max_rejected: int = 5, earth: str | None = None) -> GnssInsResult:
    """The lecture's open-loop GNSS/INS KF: INS increments as control input, GNSS position measured.

    imu_meas: the raw IMU stream (never corrected); fixes: gnss_fixes(...); initial: the INS state
    at the first epoch. accel_psd_m2ps3: PSD of the white acceleration error that Q allows the
    INS increments [m^2/s^3]. use_velocity: also update with the Doppler velocity of the fixes
    (False: the lecture's position-only form). gate_probability: chi-square gate (3 dof) on each
    position fix, None = use all; at most max_rejected fixes in a row are gated out. earth: the
    mechanization of the free INS (as in closed_loop).
    """
    idx = _check_inputs(imu_meas, fixes)
    free = ins.mechanize(imu_meas, initial, earth=earth, origin_lla=fixes.origin_lla)
    n = fixes.t_s.shape[0]
    kf = kalman.KalmanFilter(np.concatenate([initial.pos_enu_m, initial.vel_enu_mps]),
                             np.diag([sigma_pos0_m ** 2] * 3 + [sigma_vel0_mps ** 2] * 3),
                             H=np.hstack([np.eye(3), np.zeros((3, 3))]), B=np.eye(6))
    gate = _Gate(gate_probability, max_rejected)
    out = _Recorder(n, 6)
    for j in range(n):
        if j > 0:
            a, b = idx[j - 1], idx[j]
            dt = float(fixes.t_s[j] - fixes.t_s[j - 1])
            F = np.eye(6)
            F[:3, 3:] = dt * np.eye(3)
            u = np.concatenate([free.pos_enu_m[b] - free.pos_enu_m[a] - free.vel_enu_mps[a] * dt,
                                free.vel_enu_mps[b] - free.vel_enu_mps[a]])
            kf.predict(u=u, F=F, Q=kalman.white_acceleration_q(dt, accel_psd_m2ps3 * np.ones(3)))
        used = _update(kf, fixes, j, gate, use_velocity)
        out.record(j, kf.x[:3], kf.x[3:], free.att_rpy_rad[idx[j]], np.zeros(3), np.zeros(3), kf.P, used, kf)
    return out.result(fixes, "open", dict(accel_psd_m2ps3=accel_psd_m2ps3))


class _Recorder:
    def __init__(self, n, dim):
        self.pos, self.vel, self.att = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.ba, self.bg = np.zeros((n, 3)), np.zeros((n, 3))
        self.P = np.zeros((n, dim, dim))
        self.updated = np.zeros(n, bool)
        self.nis = np.full(n, np.nan)

    def record(self, j, p, v, att, ba, bg, P, used, kf):
        self.pos[j], self.vel[j], self.att[j], self.ba[j], self.bg[j], self.P[j] = p, v, att, ba, bg, P
        self.updated[j] = used
        self.nis[j] = kf.nis if used else np.nan

    def result(self, fixes, mode, config):
        return GnssInsResult(t_s=fixes.t_s.copy(), pos_enu_m=self.pos, vel_enu_mps=self.vel, att_rpy_rad=self.att,
                             b_accel_mps2=self.ba, b_gyro_radps=self.bg, P=self.P, updated=self.updated,
                             nis=self.nis, mode=mode, origin_lla=fixes.origin_lla, config=config)


class _Gate:
    """Chi-square test of a whole fix: reject when y^T S^-1 y > chi2(3 dof, probability), but never
    more than max_rejected epochs in a row (then the fix is used: the INS may be the one that is off)."""

    def __init__(self, probability, max_rejected: int):
        self.limit = None if probability is None else kalman.chi2_gate(probability, 3)
        self.max_rejected = int(max_rejected)
        self.run = 0

    def accept(self, y, H, P, R) -> bool:
        if self.limit is None:
            return True
        S = H @ P @ H.T + R
        if float(y @ np.linalg.solve(S, y)) <= self.limit or self.run >= self.max_rejected:
            self.run = 0
            return True
        self.run += 1
        return False


def _update(kf, fixes: GnssFixes, j: int, gate: _Gate, use_velocity: bool, ins_pos_enu_m=None,
            ins_vel_enu_mps=None) -> bool:
    """Update at epoch j (skipped without a fix or when gated out) with the position and, if
    use_velocity and available, the Doppler velocity: z = [p_GNSS, v_GNSS] for the open loop's
    [p, v] state, z = [p_INS - p_GNSS, v_INS - v_GNSS] for the closed loop's error state
    (H = [I 0 ...; 0 I ...] in both). Returns whether a fix was used."""
    if not fixes.available[j]:
        return False
    m = 6 if use_velocity and fixes.vel_available[j] else 3
    H = np.eye(m, kf.dim_x)
    z = fixes.pos_enu_m[j]
    R = fixes.Sigma_enu_m2[j]
    if m == 6:
        z = np.concatenate([z, fixes.vel_enu_mps[j]])
        R = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), fixes.Sigma_vel_enu[j]]])
    if ins_pos_enu_m is not None:
        z = np.concatenate([ins_pos_enu_m, ins_vel_enu_mps])[:m] - z
    if not gate.accept(z[:3] - H[:3] @ kf.x, H[:3], kf.P, R[:3, :3]):
        return False
    kf.update(z, H=H, R=R)
    return True


def closed_loop(imu_meas: ins.ImuMeasurements, fixes: GnssFixes, initial: ins.NavState, imu: ins.Imu, *,
                sigma_pos0_m: float = 10.0, sigma_vel0_mps: float = 0.5, sigma_att0_rad=(0.02, 0.02, 0.1),
                sigma_ba0_mps2: float | None = None, sigma_bg0_radps: float | None = None,
                cov_rate_hz: float = 10.0, q_scale: float = 1.0,
                use_velocity: bool = True, gate_probability: float | None = None,
                max_rejected: int = 5, earth: str | None = None) -> GnssInsResult:
    """Closed-loop (error-state) GNSS/INS KF with feedback of position, velocity, attitude and biases.

    imu: the Imu description whose noise densities and bias random walks give Q (times q_scale),
    and whose turn-on bias sigmas give the initial bias covariance (unless sigma_ba0/sigma_bg0 are
    given). The mechanization runs at the IMU rate on bias-corrected data (quaternion form); the
    error covariance is propagated at cov_rate_hz; fixes update at their epochs (module docstring),
    gated as in open_loop. earth: the mechanization (course_lib.ins.propagate), by default the
    stream's: "round" (local-level, Earth rate, Coriolis, normal gravity) for real data and for the
    kit's simulated streams.
    """
    idx = _check_inputs(imu_meas, fixes)
    core = InsErrorCore(imu_meas, initial, imu, fixes.origin_lla, cov_rate_hz=cov_rate_hz, q_scale=q_scale,
                        earth=earth)
    kf = kalman.KalmanFilter(np.zeros(15), core.P0(sigma_pos0_m, sigma_vel0_mps, sigma_att0_rad,
                                                  sigma_ba0_mps2, sigma_bg0_radps))
    gate = _Gate(gate_probability, max_rejected)
    n = fixes.t_s.shape[0]
    out = _Recorder(n, 15)
    for j in range(n):
        if j > 0:
            core.predict(kf, idx[j - 1], idx[j])
        used = _update(kf, fixes, j, gate, use_velocity, core.state.pos_enu_m, core.state.vel_enu_mps)
        if used:                              # feedback, then the error state is zero again
            core.feedback(kf.x)
            kf.x = np.zeros(15)
        st = core.state
        out.record(j, st.pos_enu_m, st.vel_enu_mps, st.att_rpy_rad, core.b_a, core.b_g, kf.P, used, kf)
    return out.result(fixes, "closed", dict(cov_rate_hz=cov_rate_hz, q_scale=q_scale, imu=imu.name, earth=core.earth))


def error_state_matrix(R_nb, f_n_mps2) -> np.ndarray:
    """The 15x15 continuous error-state matrix F of dx = [dp, dv, dpsi, db_a, db_g] (module docstring):

        dp' = dv,   dv' = -[f_n]x dpsi - R db_a,   dpsi' = -R db_g,   db' = 0 (+ noise)

    R_nb (3, 3) the INS attitude C_b^n, f_n_mps2 (3,) the specific force in the navigation frame.
    Derived with sympy in notebook 11; tests/test_gnss_ins.py checks exp(F dt) against finite
    differences of the mechanization.
    """
    F = np.zeros((15, 15))
    F[0:3, 3:6] = np.eye(3)
    F[3:6, 6:9] = -ins.skew(f_n_mps2)
    F[3:6, 9:12] = -R_nb
    F[6:9, 12:15] = -R_nb
    return F


class InsErrorCore:
    """The INS and its 15-state error model shared by the closed-loop and the tightly coupled filter.

    state: the INS (NavState, n0 frame), corrected by the bias estimates b_a, b_g; predict(kf, a, b)
    runs course_lib.ins.propagate over the IMU samples a..b and propagates kf's covariance every
    1/cov_rate_hz s with Phi = I + F dt + (F dt)^2 / 2 (F of the module docstring; extra states after
    the first 15, e.g. receiver clocks, get F_extra / Q_extra); feedback(dx) applies an error estimate.
    """

    def __init__(self, imu_meas, initial, imu, origin_lla, *, cov_rate_hz=10.0, q_scale=1.0, earth=None):
        positive("cov_rate_hz", cov_rate_hz)
        q_scale = positive("q_scale", q_scale)
        self.imu, self.t = imu, imu_meas.t_s
        self.f_raw, self.w_raw = imu_meas.f_body_mps2, imu_meas.omega_body_radps
        self.earth, self.origin = ins.stream_earth(imu_meas, earth, origin_lla)
        self.g = imu_meas.g_mps2
        # continuous noise: velocity, attitude, bias drives (isotropic, so R_hat drops out). The bias
        # error is a random walk: its turn-on part is constant (no mean reversion), and the drive
        # density sqrt(2 sigma_GM^2 / tau + K^2) covers the Gauss-Markov wander and the rate random walk
        self.qc = q_scale * np.concatenate([[imu.accel_noise_density ** 2] * 3, [imu.gyro_noise_density ** 2] * 3,
                                            [imu.accel_bias_rw ** 2] * 3, [imu.gyro_bias_rw ** 2] * 3])
        self.sub = max(1, int(round(imu_meas.rate_hz / cov_rate_hz)))
        self.state = initial.copy()
        self.b_a, self.b_g = np.zeros(3), np.zeros(3)

    def P0(self, sigma_pos0_m, sigma_vel0_mps, sigma_att0_rad, sigma_ba0_mps2=None, sigma_bg0_radps=None):
        """Initial 15x15 covariance (bias sigmas default to the unit's turn-on bias sigmas)."""
        sba = self.imu.accel_bias_sigma_mps2 if sigma_ba0_mps2 is None else float(sigma_ba0_mps2)
        sbg = self.imu.gyro_bias_sigma_radps if sigma_bg0_radps is None else float(sigma_bg0_radps)
        return np.diag(np.concatenate([[sigma_pos0_m ** 2] * 3, [sigma_vel0_mps ** 2] * 3,
                                       np.broadcast_to(np.asarray(sigma_att0_rad, float) ** 2, (3,)),
                                       [max(sba, 1e-9) ** 2] * 3, [max(sbg, 1e-12) ** 2] * 3]))

    def predict(self, kf, a0: int, b0: int, extra=None):
        """Mechanize samples a0..b0 and propagate kf; extra(dt) -> (F_extra, Q_extra) for states 15.."""
        t = self.t
        f_ep, w_ep = self.f_raw[a0:b0 + 1] - self.b_a, self.w_raw[a0:b0 + 1] - self.b_g      # bias-corrected
        sol = ins.propagate(self.state, t[a0:b0 + 1], f_ep, w_ep, earth=self.earth, origin_lla=self.origin,
                            g_mps2=self.g, record=True)
        R_all = ins.quat_to_R(sol.quat)
        f_mid = 0.5 * (f_ep[1:] + f_ep[:-1])
        n = kf.dim_x
        for a in range(0, b0 - a0, self.sub):                 # one covariance step per chunk of samples
            b = min(a + self.sub, b0 - a0)
            dt = float(t[a0 + b] - t[a0 + a])
            R_hat = 0.5 * (R_all[a] + R_all[b])
            Fc = np.zeros((n, n))
            Fc[:15, :15] = self.F(R_hat, f_mid[a:b].mean(axis=0), sol.pos_enu_m[a], sol.vel_enu_mps[a])
            Q = np.zeros((n, n))
            Q[3:15, 3:15] = np.diag(self.qc) * dt
            if extra is not None:
                Fx, Qx = extra(dt)
                Fc[15:, 15:], Q[15:, 15:] = Fx, Qx
            A = Fc * dt
            kf.predict(F=np.eye(n) + A + 0.5 * A @ A, Q=Q)
        self.state = ins.NavState.trusted(sol.pos_enu_m[-1].copy(), sol.vel_enu_mps[-1].copy(),
                                          sol.att_rpy_rad[-1].copy(), sol.quat[-1].copy())

    def F(self, R_hat, f_body_mps2, pos_enu_m, vel_enu_mps) -> np.ndarray:
        """The 15x15 error-state matrix: Groves' local-level model with the Earth rate, transport rate,
        Coriolis and gravity terms (course_lib.ins_error_model) under the round-Earth mechanization,
        the flat-Earth error_state_matrix under the flat one. The n0 frame stands in for the local
        frame (they differ by distance / R_earth: 1.6e-4 rad at 1 km)."""
        if self.earth != "round":
            return error_state_matrix(R_hat, R_hat @ f_body_mps2)
        lat = math.radians(self.origin[0]) + float(pos_enu_m[1]) / geodesy.WGS84_A_M
        return error_state_matrix_earth(lat, self.origin[2] + float(pos_enu_m[2]), vel_enu_mps, R_hat, f_body_mps2)

    def feedback(self, dx):
        """Apply the error estimate dx[:15] (estimate minus truth) to the INS and the bias estimates."""
        st = self.state
        st.pos_enu_m = st.pos_enu_m - dx[0:3]
        st.vel_enu_mps = st.vel_enu_mps - dx[3:6]
        q = ins.quat_multiply(ins.quat_from_rotvec(-dx[6:9]), st.quat)
        st.quat = q / math.sqrt(float(q @ q))
        st.att_rpy_rad = ins.rpy_from_quat(st.quat)
        self.b_a, self.b_g = self.b_a - dx[9:12], self.b_g - dx[12:15]


def tightly_coupled(imu_meas: ins.ImuMeasurements, meas: gnss.GnssMeasurements, initial: ins.NavState,
                    imu: ins.Imu, *, origin_lla=None, sigma_pos0_m: float = 10.0, sigma_vel0_mps: float = 0.5,
                    sigma_att0_rad=(0.02, 0.02, 0.1), sigma_ba0_mps2: float | None = None,
                    sigma_bg0_radps: float | None = None, sigma_clock0_m: float = 100.0,
                    sigma_drift0_mps: float = 10.0, clock_bias_psd_m2ps: float = 10.0,
                    clock_drift_psd_m2ps3: float = 1.0, use_doppler: bool = True, cov_rate_hz: float = 10.0,
                    q_scale: float = 1.0, earth: str | None = None, loss=None, loss_k: float | None = None,
                    gate_probability: float | None = None) -> GnssInsResult:
    """Tightly coupled error-state GNSS/INS EKF: every pseudorange (and Doppler) updates the INS errors.

    State dx = [dp, dv, dpsi, db_a, db_g (the 15 of closed_loop), db_clk (one per system) [m],
    dd_clk [m/s]] (estimate minus truth); the nominal clock b_s, d is predicted b_s += d dt. Each row
    of an epoch gives the residual r = h(x_INS) - z with the models of course_lib.gnss:
        pseudorange      h = ||p_sv - p|| + Sagnac + b_s,      H = [J_p R, 0, 0, 0, 0, e_s, 0]
        pseudorange rate h = (v_sv - v) . u + Sagnac + d,       H = [J_p' R, J_v R, 0, 0, 0, 0, 1]
    (J from gnss.pseudorange / pseudorange_rate in ECEF, R = C_enu^ecef of the origin), so r = H dx + v
    and the update is the KF's with z = r; then the feedback of closed_loop, and b_s -= db_s, d -= dd.
    Unlike the loosely coupled filters it needs no fix: one or two satellites still update it.
    Clock process: b' = d + w_b, d' = w_d with PSDs clock_bias_psd_m2ps, clock_drift_psd_m2ps3. The
    IMU samples must include every epoch of meas (as for closed_loop). Outliers (kalman's robust
    update, per row u_i = r_i / sqrt(S_ii)): loss ("huber", "cauchy", any course_lib.robust.Loss of the
    factor graph; width loss_k); gate_probability drops rows with u_i^2 > chi2_gate(probability, 1).
    """
    if not isinstance(imu_meas, ins.ImuMeasurements):
        raise TypeError(f"imu_meas must be a course_lib.ins.ImuMeasurements, got {type(imu_meas).__name__}")
    if not isinstance(meas, gnss.GnssMeasurements):
        raise TypeError(f"meas must be course_lib.gnss.GnssMeasurements, got {type(meas).__name__}")
    origin = tuple(origin_lla) if origin_lla is not None else imu_meas.origin_lla
    if origin is None:
        raise ValueError("origin_lla is needed: the ENU frame of the INS state (the stream has none)")
    idx = _epoch_indices(imu_meas.t_s, meas.t_s)
    n_sys = int(meas.system.max()) + 1 if meas.system.size else 1
    nx = 15 + n_sys + 1
    core = InsErrorCore(imu_meas, initial, imu, origin, cov_rate_hz=cov_rate_hz, q_scale=q_scale, earth=earth)
    P0 = np.zeros((nx, nx))
    P0[:15, :15] = core.P0(sigma_pos0_m, sigma_vel0_mps, sigma_att0_rad, sigma_ba0_mps2, sigma_bg0_radps)
    P0[15:15 + n_sys, 15:15 + n_sys] = np.eye(n_sys) * sigma_clock0_m ** 2
    P0[-1, -1] = sigma_drift0_mps ** 2
    kf = kalman.KalmanFilter(np.zeros(nx), P0)
    C = geodesy.rot_enu_ecef(origin[0], origin[1])          # ENU <- ECEF; d p_ecef = C^T d p_enu
    clock_b, clock_d = _initial_clock(meas, initial, origin, n_sys, C)
    qb, qd = float(clock_bias_psd_m2ps), float(clock_drift_psd_m2ps3)
    gate = None if gate_probability is None else kalman.chi2_gate(gate_probability, 1)

    def clock_model(dt):
        F = np.zeros((n_sys + 1, n_sys + 1))
        F[:n_sys, n_sys] = 1.0
        Q = np.zeros((n_sys + 1, n_sys + 1))
        Q[:n_sys, :n_sys] = np.eye(n_sys) * (qb * dt + qd * dt ** 3 / 3) + (1 - np.eye(n_sys)) * qd * dt ** 3 / 3
        Q[:n_sys, n_sys] = Q[n_sys, :n_sys] = qd * dt ** 2 / 2
        Q[n_sys, n_sys] = qd * dt
        return F, Q

    n = meas.n_epochs
    out, clocks, residual = _Recorder(n, nx), np.zeros((n, n_sys + 1)), np.full(n, np.nan)
    for j in range(n):
        if j > 0:
            dt = float(meas.t_s[j] - meas.t_s[j - 1])
            core.predict(kf, idx[j - 1], idx[j], extra=clock_model)
            clock_b = clock_b + clock_d * dt
        st = core.state
        r, H, Rm, rows_pr = _tc_rows(meas, j, geodesy.enu_to_ecef(st.pos_enu_m, origin), C.T @ st.vel_enu_mps,
                                     clock_b, clock_d, C, n_sys, nx, use_doppler)
        used = r.size > 0
        if used:
            residual[j] = float(np.mean(np.abs(r[:rows_pr]))) if rows_pr else np.nan
            kf.update(r, H=H, R=Rm, gate=gate, loss=loss, loss_k=loss_k)
            core.feedback(kf.x)
            clock_b, clock_d = clock_b - kf.x[15:15 + n_sys], clock_d - kf.x[-1]
            kf.x = np.zeros(nx)
        st = core.state
        out.record(j, st.pos_enu_m, st.vel_enu_mps, st.att_rpy_rad, core.b_a, core.b_g, kf.P, used, kf)
        clocks[j] = np.r_[clock_b, clock_d]
    fixes_like = GnssFixes(np.asarray(meas.t_s, float).copy(), np.zeros((n, 3)), np.zeros((n, 3, 3)), origin)
    res = out.result(fixes_like, "tight", dict(cov_rate_hz=cov_rate_hz, q_scale=q_scale, imu=imu.name,
                                              earth=core.earth, use_doppler=use_doppler, loss=loss, loss_k=loss_k,
                                              gate_probability=gate_probability))
    res.config.update(clock_m=clocks, mean_abs_pr_residual_m=residual)
    return res


def _initial_clock(meas, initial, origin, n_sys, C):
    """Clock bias per system and drift at the first epoch from the INS's initial position and velocity
    (median residual of the rows of each system)."""
    rows = np.flatnonzero((meas.epoch == 0) & np.isfinite(meas.pr_m))
    p = geodesy.enu_to_ecef(initial.pos_enu_m, origin)
    v = C.T @ initial.vel_enu_mps
    b = np.zeros(n_sys)
    rng, _ = gnss.pseudorange(np.tile(p, (rows.size, 1)), np.zeros(rows.size), meas.pos_sv_ecef_m[rows])
    for s in range(n_sys):
        sel = meas.system[rows] == s
        if np.any(sel):
            b[s] = float(np.median(meas.pr_m[rows][sel] - rng[sel]))
    d = 0.0
    rr = rows[np.isfinite(meas.prr_mps[rows])]
    if rr.size:
        rate, _, _ = gnss.pseudorange_rate(np.tile(p, (rr.size, 1)), np.tile(v, (rr.size, 1)), np.zeros(rr.size),
                                           meas.pos_sv_ecef_m[rr], meas.vel_sv_ecef_mps[rr])
        d = float(np.median(meas.prr_mps[rr] - rate))
    return b, d


def _tc_rows(meas, j, p_ecef, v_ecef, clock_b, clock_d, C, n_sys, nx, use_doppler):
    """Residuals r = h(x_INS) - z, H and R of epoch j: pseudorange rows first, then Doppler rows."""
    rows = np.flatnonzero((meas.epoch == j) & np.isfinite(meas.pr_m))
    sys_ = meas.system[rows]
    h, Jp = gnss.pseudorange(np.tile(p_ecef, (rows.size, 1)), clock_b[sys_], meas.pos_sv_ecef_m[rows])
    H = np.zeros((rows.size, nx))
    H[:, 0:3] = Jp @ C.T
    H[np.arange(rows.size), 15 + sys_] = 1.0
    r, sig = h - meas.pr_m[rows], meas.sigma_pr_m[rows]
    if use_doppler:
        rr = np.flatnonzero((meas.epoch == j) & np.isfinite(meas.prr_mps))
        rate, Jp_r, Jv = gnss.pseudorange_rate(np.tile(p_ecef, (rr.size, 1)), np.tile(v_ecef, (rr.size, 1)),
                                               np.full(rr.size, clock_d), meas.pos_sv_ecef_m[rr],
                                               meas.vel_sv_ecef_mps[rr])
        Hd = np.zeros((rr.size, nx))
        Hd[:, 0:3], Hd[:, 3:6], Hd[:, -1] = Jp_r @ C.T, Jv @ C.T, 1.0
        H = np.vstack([H, Hd])
        r = np.concatenate([r, rate - meas.prr_mps[rr]])
        sig = np.concatenate([sig, meas.sigma_prr_mps[rr]])
    return r, H, np.diag(sig ** 2), rows.size
