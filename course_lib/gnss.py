"""GNSS measurement models and positioning (floor 2).

The measurement structure :class:`GnssMeasurements` is the one format every estimator of the course
reads: `course_lib.scenarios` (synthetic) and `course_lib.datasets` (real RINEX / smartphone logs)
both produce it, so WLS, the EKF and FGO run unchanged on simulated and real data.

Measurements are stored flat, one row per (epoch, satellite), with `epoch` giving the epoch index:
this is what lets FGO evaluate all pseudorange factors of a batch in one vectorized call.

Models (derived in notebooks/08_gnss_positioning.ipynb), with corrections already applied to the
pseudorange (satellite clock, ionosphere, troposphere removed):

    rho = ||p_sat - p_rx|| + (omega_e / c) (x_sat y_rx - y_sat x_rx) + b_sys + eps       [m]
    rho_dot = (v_sat - v_rx) . u + (omega_e / c)(vy_sat x_rx + y_sat vx_rx - vx_sat y_rx - x_sat vy_rx) + d + eps
                                                                                          [m/s]
with u = (p_sat - p_rx) / ||p_sat - p_rx|| the unit line-of-sight vector from receiver to satellite,
b_sys the receiver clock bias of the satellite's constellation (metres) and d the receiver clock
drift (m/s, common to all constellations: one oscillator).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Iterator

import numpy as np

from ._validate import as_array

C_MPS = 299_792_458.0
"""Speed of light [m/s]."""
OMEGA_E_RADPS = 7.2921151467e-5
"""Earth rotation rate (WGS-84) [rad/s]."""

GPS, BDS = 0, 1
SYSTEM_NAMES = {GPS: "GPS", BDS: "BDS"}


@dataclass
class GnssMeasurements:
    """GNSS measurements of N epochs, K rows (one per epoch and satellite), with optional truth.

    Per epoch (length N):
      t_s            time of each epoch since the first one [s]
      tow_s          GPS time of week of each epoch [s] (NaN when not known)
    Per row (length K):
      epoch          epoch index in [0, N) of the row (non-decreasing)
      sv             satellite identifier, e.g. "G05", "C14"
      system         constellation code (GPS=0, BDS=1)
      pos_sv_ecef_m  satellite position at transmit time, ECEF at reception time [m] (K, 3)
      vel_sv_ecef_mps satellite velocity, ECEF [m/s] (K, 3)
      pr_m           corrected pseudorange [m] (sat clock, iono, tropo removed); NaN = missing
      prr_mps        corrected pseudorange rate [m/s] (from Doppler; sat clock drift removed); NaN = missing
      sigma_pr_m     1-sigma pseudorange noise used for weighting [m]
      sigma_prr_mps  1-sigma pseudorange-rate noise [m/s]
      cn0_dbhz       carrier-to-noise density [dB-Hz]
      el_deg         satellite elevation seen from the (true or approximate) receiver [deg]
      az_deg         satellite azimuth [deg]
    Optional truth (for evaluation only; never read by an estimator):
      truth_pos_ecef_m (N, 3), truth_vel_ecef_mps (N, 3), truth_clock_bias_m (N, n_systems),
      truth_clock_drift_mps (N,), and per row truth_nlos (K,) bool and truth_pr_error_m (K,).
    """

    t_s: np.ndarray
    epoch: np.ndarray
    sv: np.ndarray
    system: np.ndarray
    pos_sv_ecef_m: np.ndarray
    vel_sv_ecef_mps: np.ndarray
    pr_m: np.ndarray
    prr_mps: np.ndarray
    sigma_pr_m: np.ndarray
    sigma_prr_mps: np.ndarray
    cn0_dbhz: np.ndarray
    el_deg: np.ndarray
    az_deg: np.ndarray
    tow_s: np.ndarray | None = None
    truth_pos_ecef_m: np.ndarray | None = None
    truth_vel_ecef_mps: np.ndarray | None = None
    truth_clock_bias_m: np.ndarray | None = None
    truth_clock_drift_mps: np.ndarray | None = None
    truth_nlos: np.ndarray | None = None
    truth_pr_error_m: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    _ROW_FIELDS = ("epoch", "sv", "system", "pos_sv_ecef_m", "vel_sv_ecef_mps", "pr_m", "prr_mps",
                   "sigma_pr_m", "sigma_prr_mps", "cn0_dbhz", "el_deg", "az_deg", "truth_nlos",
                   "truth_pr_error_m")
    _EPOCH_FIELDS = ("t_s", "tow_s", "truth_pos_ecef_m", "truth_vel_ecef_mps", "truth_clock_bias_m",
                     "truth_clock_drift_mps")

    def __post_init__(self):
        self.t_s = as_array("t_s", self.t_s, ndim=1)
        n = self.t_s.shape[0]
        self.epoch = np.asarray(self.epoch, dtype=np.int64)
        k = self.epoch.shape[0]
        if k and (self.epoch.min() < 0 or self.epoch.max() >= n):
            raise ValueError(f"epoch indices must lie in [0, {n}), got [{self.epoch.min()}, {self.epoch.max()}]")
        if k and np.any(np.diff(self.epoch) < 0):
            raise ValueError("rows must be sorted by epoch (epoch index non-decreasing)")
        self.sv = np.asarray(self.sv, dtype=str)
        self.system = np.asarray(self.system, dtype=np.int64)
        for name in ("pos_sv_ecef_m", "vel_sv_ecef_mps"):
            setattr(self, name, as_array(name, getattr(self, name), shape=(k, 3)))
        for name in ("pr_m", "prr_mps", "sigma_pr_m", "sigma_prr_mps", "cn0_dbhz", "el_deg", "az_deg"):
            setattr(self, name, as_array(name, getattr(self, name), shape=(k,), finite=False))
        for name in ("sv", "system"):
            if getattr(self, name).shape != (k,):
                raise ValueError(f"{name} must have shape ({k},), got {getattr(self, name).shape}")
        if self.tow_s is None:
            self.tow_s = np.full(n, np.nan)
        for name in ("sigma_pr_m", "sigma_prr_mps"):
            s = getattr(self, name)
            if np.any(~(s > 0)):
                i = int(np.argmax(~(s > 0)))
                raise ValueError(f"{name} must be positive, got {s[i]!r} at row {i} (epoch {self.epoch[i]})")

    # ---- sizes -------------------------------------------------------------------------------
    @property
    def n_epochs(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_rows(self) -> int:
        return int(self.epoch.shape[0])

    @property
    def systems(self) -> np.ndarray:
        """Sorted constellation codes present (the receiver has one clock bias per entry)."""
        return np.unique(self.system)

    def rows_of(self, k: int) -> slice:
        """Row slice of epoch k (rows are sorted by epoch)."""
        lo, hi = np.searchsorted(self.epoch, [k, k + 1])
        return slice(int(lo), int(hi))

    def epoch_slices(self) -> list[slice]:
        edges = np.searchsorted(self.epoch, np.arange(self.n_epochs + 1))
        return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]

    def satellites_per_epoch(self, usable_only: bool = True) -> np.ndarray:
        ok = np.isfinite(self.pr_m) if usable_only else np.ones(self.n_rows, bool)
        return np.bincount(self.epoch[ok], minlength=self.n_epochs)

    # ---- selection -----------------------------------------------------------------------------
    def select_rows(self, mask) -> "GnssMeasurements":
        """Keep the rows where `mask` is True (epochs are kept, even if left empty)."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_rows,):
            raise ValueError(f"row mask must have shape ({self.n_rows},), got {mask.shape}")
        changes = {}
        for name in self._ROW_FIELDS:
            v = getattr(self, name)
            if v is not None:
                changes[name] = v[mask]
        return replace(self, **changes)

    def select_epochs(self, start: int, stop: int) -> "GnssMeasurements":
        """Epochs start..stop-1 as a new measurement set (epoch indices renumbered from 0)."""
        if not (0 <= start < stop <= self.n_epochs):
            raise ValueError(f"epoch range must satisfy 0 <= start < stop <= {self.n_epochs}, got {start}, {stop}")
        rows = (self.epoch >= start) & (self.epoch < stop)
        changes = {}
        for name in self._ROW_FIELDS:
            v = getattr(self, name)
            if v is not None:
                changes[name] = v[rows]
        changes["epoch"] = self.epoch[rows] - start
        for name in self._EPOCH_FIELDS:
            v = getattr(self, name)
            if v is not None:
                changes[name] = v[start:stop]
        changes["t_s"] = self.t_s[start:stop] - self.t_s[start]
        return replace(self, **changes)

    def copy(self) -> "GnssMeasurements":
        return replace(self, **{f.name: (getattr(self, f.name).copy() if isinstance(getattr(self, f.name), np.ndarray)
                                         else getattr(self, f.name)) for f in fields(self)})


# ---- measurement models (vectorized over rows) ---------------------------------------------------

def geometric_range(pos_rx_ecef_m, pos_sv_ecef_m):
    """Range with the Earth-rotation (Sagnac) term and its Jacobian with respect to p_rx.

    r = ||p_sat - p_rx|| + (omega_e / c) (x_sat y_rx - y_sat x_rx)
    dr/dp_rx = -u^T + (omega_e / c) [y_sat, -x_sat, 0]

    pos_rx_ecef_m (K, 3) or (3,), pos_sv_ecef_m (K, 3) [m]. Returns r (K,) [m], J (K, 3) [-], u (K, 3).
    """
    p_rx = np.asarray(pos_rx_ecef_m, dtype=float)
    p_sv = np.asarray(pos_sv_ecef_m, dtype=float)
    d = p_sv - p_rx
    norm = np.sqrt(np.einsum("ij,ij->i", d, d)) if d.ndim == 2 else np.array([np.linalg.norm(d)])
    d2 = d.reshape(-1, 3)
    u = d2 / norm[:, None]
    p_rx2 = np.broadcast_to(p_rx, d2.shape)
    p_sv2 = p_sv.reshape(-1, 3) if p_sv.ndim == 2 else np.broadcast_to(p_sv, d2.shape)
    k = OMEGA_E_RADPS / C_MPS
    r = norm + k * (p_sv2[:, 0] * p_rx2[:, 1] - p_sv2[:, 1] * p_rx2[:, 0])
    J = -u.copy()
    J[:, 0] += k * p_sv2[:, 1]
    J[:, 1] -= k * p_sv2[:, 0]
    return r, J, u


def pseudorange(pos_rx_ecef_m, clock_bias_m, pos_sv_ecef_m):
    """Predicted corrected pseudorange h(x) = r(p_rx) + b and its Jacobians.

    pos_rx_ecef_m (K, 3) [m], clock_bias_m (K,) [m] (bias of each row's constellation),
    pos_sv_ecef_m (K, 3) [m]. Returns rho (K,) [m] and J_pos (K, 3); d rho / d b = 1.
    """
    r, J, _ = geometric_range(pos_rx_ecef_m, pos_sv_ecef_m)
    return r + np.asarray(clock_bias_m, dtype=float), J


def pseudorange_rate(pos_rx_ecef_m, vel_rx_ecef_mps, clock_drift_mps, pos_sv_ecef_m, vel_sv_ecef_mps):
    """Predicted pseudorange rate and its Jacobians with respect to p_rx, v_rx (d/d drift = 1).

    rho_dot = (v_sat - v_rx) . u + (omega_e / c)(vy_sat x_rx + y_sat vx_rx - vx_sat y_rx - x_sat vy_rx) + d

    Arguments (K, 3) [m], (K, 3) [m/s], (K,) [m/s], (K, 3) [m], (K, 3) [m/s].
    Returns rho_dot (K,) [m/s], J_pos (K, 3) [1/s], J_vel (K, 3) [-].
    """
    p_rx = np.atleast_2d(np.asarray(pos_rx_ecef_m, dtype=float))
    v_rx = np.atleast_2d(np.asarray(vel_rx_ecef_mps, dtype=float))
    p_sv = np.atleast_2d(np.asarray(pos_sv_ecef_m, dtype=float))
    v_sv = np.atleast_2d(np.asarray(vel_sv_ecef_mps, dtype=float))
    p_rx, v_rx = np.broadcast_to(p_rx, p_sv.shape), np.broadcast_to(v_rx, p_sv.shape)
    d = p_sv - p_rx
    norm = np.sqrt(np.einsum("ij,ij->i", d, d))
    u = d / norm[:, None]
    dv = v_sv - v_rx
    k = OMEGA_E_RADPS / C_MPS
    rate = (np.einsum("ij,ij->i", dv, u)
            + k * (v_sv[:, 1] * p_rx[:, 0] + p_sv[:, 1] * v_rx[:, 0] - v_sv[:, 0] * p_rx[:, 1] - p_sv[:, 0] * v_rx[:, 1])
            + np.asarray(clock_drift_mps, dtype=float))
    # d(dv . u)/d p_rx = -(dv - (dv.u) u) / ||d||
    proj = dv - np.einsum("ij,ij->i", dv, u)[:, None] * u
    J_pos = -proj / norm[:, None]
    J_pos[:, 0] += k * v_sv[:, 1]
    J_pos[:, 1] -= k * v_sv[:, 0]
    J_vel = -u.copy()
    J_vel[:, 0] += k * p_sv[:, 1]
    J_vel[:, 1] -= k * p_sv[:, 0]
    return rate, J_pos, J_vel
