"""Settings and the result type shared by RTK-EKF and RTK-FGO (one name per model quantity)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .. import robust
from ..geodesy import ecef_to_lla, rot_enu_ecef
from ..optim import Status

__all__ = ["RtkConfig", "RtkResult", "accel_psd_ecef"]


@dataclass(frozen=True)
class RtkConfig:
    """The RTK models, the same for the EKF and the factor graph.

    Motion: constant velocity driven by white acceleration of PSD accel_psd_h_m2ps3 (east, north)
    and accel_psd_v_m2ps3 (up) [m^2/s^3]. Measurements: sigma_phase_m and sigma_pr_m, one
    receiver's zenith 1-sigma of carrier phase and code [m], scaled with elevation as RTKLIB
    (course_lib.rtk.sigma_elevation_m); elevation_mask_deg. Ambiguities: sigma_amb0_cyc, the
    1-sigma of a new ambiguity around its code-minus-phase start value [cycles]; ambiguities are
    constant between slips. Fixing: ratio_threshold (LAMBDA ratio test), partial (partial fixing),
    hold (EKF only: fix-and-hold, the fixed DD ambiguities are fed back as measurements).
    Robustness: loss ("l2", "huber", "cauchy" ... or a course_lib.robust.Loss) and loss_k (its
    width in sigmas of the whitened residual). Slips (course_lib.rtk.detect_cycle_slips): slip_n_sigma, the
    threshold in sigmas of the phase noise model (sigma_phase_m, elevation, time between epochs),
    sigma_doppler_hz, the rover Doppler's 1-sigma (phase minus integrated Doppler).
    Start: sigma_pos0_m, sigma_vel0_mps around the first DD code solution.
    """

    accel_psd_h_m2ps3: float = 1.0
    accel_psd_v_m2ps3: float = 1.0
    sigma_phase_m: float = 0.003
    sigma_pr_m: float = 0.3
    elevation_mask_deg: float = 15.0
    sigma_amb0_cyc: float = 30.0
    ratio_threshold: float = 3.0
    partial: bool = False
    hold: bool = False
    loss: object = "l2"
    loss_k: float | None = None
    slip_n_sigma: float = 5.0
    sigma_doppler_hz: float = 0.1
    sigma_pos0_m: float = 30.0
    sigma_vel0_mps: float = 10.0
    max_gdop: float = 30.0
    min_ar_sats: int = 5
    min_lock_epochs: int = 5
    ar_elevation_mask_deg: float = 15.0
    chi2_alpha: float = 1e-3
    max_fail_rate: float | None = None
    hold_var_cyc2: float = 1e-3
    amb_rw_cyc: float = 1e-4

    def __post_init__(self):
        for name in ("accel_psd_h_m2ps3", "accel_psd_v_m2ps3", "sigma_phase_m", "sigma_pr_m", "sigma_amb0_cyc",
                     "ratio_threshold", "slip_n_sigma", "sigma_doppler_hz", "sigma_pos0_m", "sigma_vel0_mps", "max_gdop",
                     "min_ar_sats", "min_lock_epochs", "chi2_alpha", "hold_var_cyc2", "amb_rw_cyc"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (isinstance(self.ar_elevation_mask_deg, (int, float)) and -90 <= self.ar_elevation_mask_deg <= 90):
            raise ValueError(f"ar_elevation_mask_deg must be an elevation in degrees, got {self.ar_elevation_mask_deg!r}")
        if self.max_fail_rate is not None and not (0 < self.max_fail_rate < 1):
            raise ValueError(f"max_fail_rate must be None or a probability in (0, 1), got {self.max_fail_rate!r}")
        if not self.chi2_alpha < 1:
            raise ValueError(f"chi2_alpha must be a probability in (0, 1), got {self.chi2_alpha!r}")
        robust.get(self.loss, self.loss_k)

    @property
    def loss_fn(self) -> robust.Loss:
        return robust.get(self.loss, self.loss_k)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["loss"] = str(self.loss_fn)
        return d


def accel_psd_ecef(pos_ecef_m, psd_h: float, psd_v: float) -> np.ndarray:
    """White-acceleration PSD given in ENU (horizontal, vertical) rotated to ECEF: R^T S_enu R."""
    lla = ecef_to_lla(pos_ecef_m)
    R = rot_enu_ecef(lla[0], lla[1])
    return R.T @ np.diag([psd_h, psd_h, psd_v]) @ R


@dataclass
class RtkResult:
    """RTK solution of N epochs, state per epoch [p (3), v (3)] in ECEF [m, m/s].

    x (N, 6): the reported state (fixed where the ambiguities were fixed, float elsewhere; NaN where
    no solution); cov (N, 6, 6) its covariance; x_float (N, 6), cov_float (N, 6, 6): the float
    solution; fixed (N,) bool: a fix that passed every validation test; fix_status (N,) str: "fixed",
    the validation test that failed (course_lib.rtk.FIX_TESTS) or "no solution"; ratio (N,) LAMBDA
    ratio (NaN where not tried); n_dd (N,) DD phase
    measurements used; n_fixed (N,) DD ambiguities fixed; slips (N, S) bool, where a new
    ambiguity started. cost: final cost of the factor graph (None for the EKF); converged, status
    (course_lib.optim.Status), message; history: cost per Gauss-Newton iteration (FGO) or None;
    solver ("ekf", "fgo", "fgo-window"), config (the RtkConfig as a dict); time_s: run time.
    """

    t_s: np.ndarray
    x: np.ndarray
    cov: np.ndarray
    x_float: np.ndarray
    cov_float: np.ndarray
    fixed: np.ndarray
    ratio: np.ndarray
    n_dd: np.ndarray
    n_fixed: np.ndarray
    slips: np.ndarray
    converged: bool
    status: Status
    message: str
    solver: str
    cost: float | None = None
    history: list | None = None
    config: dict = field(default_factory=dict)
    time_s: float = float("nan")
    fix_status: np.ndarray | None = None

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def pos_float_ecef_m(self) -> np.ndarray:
        return self.x_float[:, 0:3]

    @property
    def fix_rate(self) -> float:
        ok = np.isfinite(self.x[:, 0])
        return float(self.fixed[ok].mean()) if ok.any() else 0.0

    def wrong_fixes(self, truth_pos_ecef_m, tol_m: float = 0.10) -> int:
        """Epochs reported fixed whose 3D error exceeds tol_m (10 cm): fixes to a wrong integer vector."""
        e = self.errors_3d_m(truth_pos_ecef_m, "fixed")
        return int(np.sum(e > tol_m))

    def fix_summary(self, truth_pos_ecef_m, tol_m: float = 0.10) -> dict:
        """{fix_rate, wrong_fixes, n_fixed, status counts}: the fix rate always beside the wrong fixes."""
        st = self.fix_status if self.fix_status is not None else np.where(self.fixed, "fixed", "float")
        names, counts = np.unique(st, return_counts=True)
        return dict(fix_rate=self.fix_rate, wrong_fixes=self.wrong_fixes(truth_pos_ecef_m, tol_m),
                    n_fixed=int(self.fixed.sum()), status={str(a): int(b) for a, b in zip(names, counts)})

    def errors_3d_m(self, truth_pos_ecef_m, which: str = "reported") -> np.ndarray:
        """3D error per epoch [m] of the reported ("reported"), "float" or "fixed" (NaN where not
        fixed) positions against truth (N, 3) or (3,)."""
        pos = {"reported": self.x, "float": self.x_float}.get(which, self.x)[:, 0:3]
        e = np.linalg.norm(pos - np.asarray(truth_pos_ecef_m, dtype=float), axis=-1)
        if which == "fixed":
            e = np.where(self.fixed, e, np.nan)
        return e
