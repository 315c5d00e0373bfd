"""Motion and clock models of GNSS positioning (floor 2a, models). Derived in
notebooks/09_kalman_filter.ipynb; the factor graph of notebooks/12_factor_graphs.ipynb uses the same.

One model, two estimators: the EKF (course_lib.kalman.gnss_ekf) discretises it into F and Q, the factor
graph (course_lib.fgo) whitens the same Q into its motion and clock factors. `GnssMotionModel`
holds every parameter under the one name both sides read, so "the same model on both sides"
holds by construction:

    accel_psd_h_m2ps3, accel_psd_v_m2ps3   white-acceleration PSD, horizontal (E, N) and vertical (U)
    clock_bias_psd_m2ps                    receiver clock bias PSD S_b ("white frequency")
    clock_drift_psd_m2ps3                  receiver clock drift PSD S_d ("random-walk frequency")
    isb_psd_m2ps                           inter-system bias random walk
    sigma_pr_m, sigma_prr_mps              measurement sigmas (None: each row's own, from the data)
    loss, loss_k                           robust loss of the pseudoranges (course_lib.robust) and its
                                           width in sigmas of the whitened residual
    gate_probability                       hard chi-square gate of the EKF (None: no gate)

Contents
  white_acceleration_q, clock_q   process noise from continuous PSDs (Van Loan, exact)
  accel_psd_ecef                  the ENU (horizontal / vertical) PSD rotated to ECEF
  gnss_process_model              F, Q over dt of the state [p (3), v (3), b_1..b_ns, d]
  predict_state                   x_k from x_{k-1} by the same model (a warm start)
  GnssMotionModel                 the shared configuration
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from . import robust
from ._validate import as_array, positive

__all__ = ["white_acceleration_q", "clock_q", "accel_psd_ecef", "gnss_process_model", "predict_state",
           "GnssMotionModel", "sym_psd"]


def sym_psd(name: str, value, n: int) -> np.ndarray:
    """A symmetric positive semi-definite (n, n) matrix (a scalar means scalar * I), or ValueError."""
    arr = np.asarray(value, dtype=float) if np.ndim(value) else float(value) * np.eye(n)
    arr = as_array(name, arr, shape=(n, n))
    scale = max(1.0, float(np.abs(arr).max(initial=0.0)))
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-12 * scale):
        raise ValueError(f"{name} must be symmetric")
    low = float(np.linalg.eigvalsh(arr).min()) if n else 0.0
    if low < -1e-10 * scale:
        raise ValueError(f"{name} must be positive semi-definite (a covariance), smallest eigenvalue {low:.3g}")
    return arr


def white_acceleration_q(dt_s: float, accel_psd) -> np.ndarray:
    """Process noise of the constant-velocity model driven by white acceleration.

    Continuous model per axis: p' = v, v' = a, a white with power spectral density S_a
    [m^2/s^3] (E[a(t) a(t')] = S_a delta(t - t')). Discretised over dt (integral of
    Phi(tau) G S_a G^T Phi(tau)^T, derived in notebooks/09_kalman_filter.ipynb):

        Q = [[S_a dt^3/3, S_a dt^2/2],
             [S_a dt^2/2, S_a dt    ]]          for the state [p (d,), v (d,)]

    accel_psd: scalar (same PSD on one axis), (d,) per-axis PSDs, or a (d, d) PSD matrix (e.g. a
    horizontal/vertical PSD rotated from ENU to ECEF). dt_s [s] > 0. Returns Q (2d, 2d).
    """
    dt = positive("dt_s", dt_s)
    S = np.asarray(accel_psd, dtype=float)
    if S.ndim == 0:
        S = S.reshape(1, 1)
    elif S.ndim == 1:
        S = np.diag(S)
    S = sym_psd("accel_psd", S, S.shape[0])
    return np.block([[S * dt**3 / 3.0, S * dt**2 / 2.0], [S * dt**2 / 2.0, S * dt]])


def clock_q(dt_s: float, clock_bias_psd_m2ps: float, clock_drift_psd_m2ps3: float, n_systems: int = 1,
            isb_psd_m2ps: float = 0.0) -> np.ndarray:
    """Process noise of the receiver clock [b_1 .. b_ns (m), d (m/s)].

    Continuous two-state clock model: b' = d + w_b, d' = w_d, with white noises of PSDs S_b
    [m^2/s] (bias, "white frequency" noise) and S_d [m^2/s^3] (drift, "random-walk frequency").
    Each constellation's bias is b_s = b + delta_s, the one oscillator's bias plus an
    inter-system bias delta_s that random-walks with PSD S_isb [m^2/s]. Discretised over dt:

        Q[b_s, b_t] = S_b dt + S_d dt^3/3 + [s = t] S_isb dt
        Q[b_s, d]   = S_d dt^2/2
        Q[d, d]     = S_d dt

    For a TCXO with Allan-variance coefficients h_0, h_-2: S_b = c^2 h_0 / 2,
    S_d = 2 pi^2 c^2 h_-2. Returns Q (ns+1, ns+1).
    """
    dt = positive("dt_s", dt_s)
    for name, v in (("clock_bias_psd_m2ps", clock_bias_psd_m2ps), ("clock_drift_psd_m2ps3", clock_drift_psd_m2ps3),
                    ("isb_psd_m2ps", isb_psd_m2ps)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a non-negative number, got {v!r}")
    ns = int(n_systems)
    if ns < 1:
        raise ValueError(f"n_systems must be at least 1, got {n_systems!r}")
    Q = np.empty((ns + 1, ns + 1))
    Q[:ns, :ns] = clock_bias_psd_m2ps * dt + clock_drift_psd_m2ps3 * dt**3 / 3.0
    Q[:ns, :ns] += np.eye(ns) * isb_psd_m2ps * dt
    Q[:ns, ns] = Q[ns, :ns] = clock_drift_psd_m2ps3 * dt**2 / 2.0
    Q[ns, ns] = clock_drift_psd_m2ps3 * dt
    return Q


def accel_psd_ecef(pos_ecef_m, accel_psd_h_m2ps3: float, accel_psd_v_m2ps3: float) -> np.ndarray:
    """The white-acceleration PSD given in ENU, diag(S_h, S_h, S_v), rotated to ECEF at pos_ecef_m:
    S_ecef = R^T S_enu R with R = geodesy.rot_enu_ecef (ECEF -> ENU). Returns (3, 3) [m^2/s^3]."""
    from . import geodesy

    p = as_array("pos_ecef_m", pos_ecef_m, shape=(3,))
    if not np.any(p):
        raise ValueError("pos_ecef_m is the Earth's centre: the local ENU frame is undefined there "
                         "(start from a position fix)")
    h, v = positive("accel_psd_h_m2ps3", accel_psd_h_m2ps3), positive("accel_psd_v_m2ps3", accel_psd_v_m2ps3)
    lat, lon, _ = geodesy.ecef_to_lla(p)
    R = geodesy.rot_enu_ecef(lat, lon)
    return R.T @ np.diag([h, h, v]) @ R


def gnss_process_model(dt_s: float, n_systems: int, accel_psd_ecef_m2ps3, clock_bias_psd_m2ps: float,
                       clock_drift_psd_m2ps3: float, isb_psd_m2ps: float = 0.0):
    """F and Q of the GNSS EKF over dt for the state [p (3), v (3), b_1..b_ns, d] (contract order).

        p_k = p_{k-1} + v_{k-1} dt,  v_k = v_{k-1},  b_s,k = b_s,k-1 + d_{k-1} dt,  d_k = d_{k-1}

    Q = blockdiag(white_acceleration_q(dt, accel_psd_ecef), clock_q(dt, ...)).
    accel_psd_ecef_m2ps3: (3, 3) PSD matrix [m^2/s^3] in ECEF (or scalar / (3,)).
    """
    ns = int(n_systems)
    n = 7 + ns
    dt = positive("dt_s", dt_s)
    F = np.eye(n)
    F[0:3, 3:6] = np.eye(3) * dt
    F[6:6 + ns, 6 + ns] = dt
    Q = np.zeros((n, n))
    S = np.asarray(accel_psd_ecef_m2ps3, dtype=float)
    Q[0:6, 0:6] = white_acceleration_q(dt, S if S.ndim else np.full(3, float(S)))
    Q[6:, 6:] = clock_q(dt, clock_bias_psd_m2ps, clock_drift_psd_m2ps3, ns, isb_psd_m2ps)
    return F, Q


def predict_state(x_prev, dt_s: float, *, vel=slice(3, 6), bias=None, i_drift=None) -> np.ndarray:
    """x_k = F x_{k-1} of the constant-velocity and clock model without forming F: p += dt v,
    b_s += dt d. vel / bias / i_drift locate v, the biases and the drift in x (None: not a state)."""
    x = np.array(x_prev, dtype=float, copy=True)
    dt = float(dt_s)
    if vel is not None:
        x[0:3] += dt * x[vel]
    if bias is not None and i_drift is not None:
        x[bias] += dt * x[i_drift]
    return x


@dataclass(frozen=True)
class GnssMotionModel:
    """The motion, clock and noise model of GNSS positioning, shared by the EKF and the factor graph.

    Defaults: 0.5 m^2/s^3 horizontally (a velocity random walk of 0.7 m/s per sqrt(s): a car in
    town), 0.1 vertically; S_b = S_d = 1, far above a TCXO (S_b ~ 0.01, S_d ~ 0.04): a loose clock
    also suits phones, whose clocks wander. sigma_pr_m / sigma_prr_mps: None uses each row's own
    sigma (GnssMeasurements.sigma_pr_m, .sigma_prr_mps), a number replaces them all.
    loss: None / "l2" (plain least squares), "huber", "cauchy", "cauchy_like" (robust.CauchyLike, the
    EKF's NIS inflation), ... or a course_lib.robust.Loss;
    loss_k: its width in sigmas (None: the loss's default, 1.345 for Huber, 2.3849 for Cauchy).
    gate_probability: the EKF's hard chi-square gate (each y_i^2 / S_ii against
    chi2_gate(gate_probability)); the factor graph has no hard gate.
    """

    accel_psd_h_m2ps3: float = 0.5
    accel_psd_v_m2ps3: float = 0.1
    clock_bias_psd_m2ps: float = 1.0
    clock_drift_psd_m2ps3: float = 1.0
    isb_psd_m2ps: float = 1e-4
    sigma_pr_m: float | None = None
    sigma_prr_mps: float | None = None
    loss: object = None
    loss_k: float | None = None
    gate_probability: float | None = None

    def __post_init__(self):
        for name in ("accel_psd_h_m2ps3", "accel_psd_v_m2ps3", "clock_bias_psd_m2ps", "clock_drift_psd_m2ps3"):
            positive(name, getattr(self, name))
        if not (np.isfinite(self.isb_psd_m2ps) and self.isb_psd_m2ps >= 0):
            raise ValueError(f"isb_psd_m2ps must be a non-negative number, got {self.isb_psd_m2ps!r}")
        for name in ("sigma_pr_m", "sigma_prr_mps", "loss_k"):
            if getattr(self, name) is not None:
                positive(name, getattr(self, name))
        if self.gate_probability is not None and not 0.0 < float(self.gate_probability) < 1.0:
            raise ValueError(f"gate_probability must lie in (0, 1) or be None, got {self.gate_probability!r}")
        self.loss_fn()  # an unknown loss name fails here, not in the middle of a run

    def loss_fn(self):
        """The course_lib.robust.Loss of the pseudoranges, or None for plain least squares."""
        return robust.kernel(self.loss, self.loss_k)

    def accel_psd_ecef(self, pos_ecef_m) -> np.ndarray:
        """This model's white-acceleration PSD rotated to ECEF at pos_ecef_m (3, 3) [m^2/s^3]."""
        return accel_psd_ecef(pos_ecef_m, self.accel_psd_h_m2ps3, self.accel_psd_v_m2ps3)

    def transition(self, dt_s: float, n_systems: int, accel_psd_ecef_m2ps3) -> tuple:
        """(F, Q) over dt for [p, v, b_1..b_ns, d] (gnss_process_model with this model's PSDs)."""
        return gnss_process_model(dt_s, n_systems, accel_psd_ecef_m2ps3, self.clock_bias_psd_m2ps,
                                  self.clock_drift_psd_m2ps3, self.isb_psd_m2ps)

    def sigmas(self, meas) -> tuple:
        """(sigma_pr_m (rows,), sigma_prr_mps (rows,)) of the measurements under this model."""
        pr = meas.sigma_pr_m if self.sigma_pr_m is None else np.full(meas.n_rows, float(self.sigma_pr_m))
        prr = meas.sigma_prr_mps if self.sigma_prr_mps is None else np.full(meas.n_rows, float(self.sigma_prr_mps))
        return pr, prr

    def motion_model(self) -> "GnssMotionModel":
        """This configuration as a plain GnssMotionModel (the shared fields only)."""
        names = {f.name for f in fields(GnssMotionModel)}
        return GnssMotionModel(**{n: getattr(self, n) for n in names})

    def replace(self, **changes):
        """A copy with some fields changed (dataclasses.replace)."""
        return replace(self, **changes)
