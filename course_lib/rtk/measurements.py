"""Base + rover carrier-phase measurements, single and double differences, cycle slips.

Models (derived in notebooks/16_rtk_carrier_phase.ipynb). For receiver r and satellite s, in metres,

    P_r^s      = rho_r^s + c (dt_r - dt^s) + I_r^s + T_r^s + eps_P                      (code)
    lambda phi_r^s = rho_r^s + c (dt_r - dt^s) - I_r^s + T_r^s + lambda N_r^s + eps_phi (carrier)

with rho the geometric range (Sagnac term included, course_lib.gnss.geometric_range), N an integer
while the receiver keeps lock. The single difference rover - base (SD) removes the satellite clock
and, on a short baseline, almost all of I and T; the double difference against a reference
satellite of the same constellation (DD) removes the receiver clocks:

    DD phi [m] = DD rho + lambda DD N + eps,       DD N = N^{s} - N^{ref} (rover - base) in Z.

Double differences are formed with the operator D (one row per non-reference satellite: +1 at the
satellite, -1 at its constellation's reference), so Cov(DD) = D Cov(SD) D^T: every DD shares the
reference satellite's noise, and the DDs are correlated.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import optim
from .._validate import as_array
from ..gnss import geometric_range

__all__ = ["RtkMeasurements", "FREQ_L1_HZ", "WAVELENGTH_L1_M", "single_difference", "reference_satellites",
           "dd_operator", "double_difference", "dd_covariance", "sigma_elevation_m", "detect_cycle_slips",
           "dd_code_position", "dd_code_positions", "sd_ranges", "slip_sigma_m"]

FREQ_L1_HZ = 1575.42e6
"""GPS L1 carrier frequency [Hz]."""
WAVELENGTH_L1_M = 299_792_458.0 / FREQ_L1_HZ
"""GPS L1 wavelength [m] (about 0.1903 m)."""

LLI_SLIP = 1
"""RINEX loss-of-lock indicator bit 0: lock lost between the previous and this observation."""


@dataclass
class RtkMeasurements:
    """Code and carrier phase of a rover and a base at N common epochs for S satellites.

    Time: time_ns (N,) int64, GPS time in integer nanoseconds since 1980-01-06 (exact for carrier
    phase; float64 seconds since 1980 resolve only 0.24 us); t_s (N,) seconds since the first epoch;
    week (N,) and tow_s (N,) GPS week and seconds of week.
    Satellites: sv (S,) names ("G05"), system (S,) constellation codes, wavelength_m (S,).
    Per epoch and satellite (N, S), NaN where missing: pr_rover_m, pr_base_m [m] (code),
    phase_rover_cyc, phase_base_cyc [cycles] (carrier), lli_rover, lli_base (int, RINEX
    loss-of-lock indicator, 0 where absent), el_deg (seen from the rover); optional snr_rover_dbhz
    and doppler_rover_hz (not used by the estimators).
    Satellite positions at each receiver's transmit time, in the ECEF frame of transmit time
    (the Sagnac term of the range accounts for the Earth turning): pos_sv_rover_ecef_m,
    pos_sv_base_ecef_m (N, S, 3) [m]. base_pos_ecef_m (3,) [m], known.
    Optional truth: truth_pos_ecef_m (N, 3); truth_sd_ambiguity (N, S) integer SD ambiguities
    (rover - base) for simulated data. meta: where the data come from.
    """

    time_ns: np.ndarray
    sv: np.ndarray
    system: np.ndarray
    wavelength_m: np.ndarray
    pr_rover_m: np.ndarray
    pr_base_m: np.ndarray
    phase_rover_cyc: np.ndarray
    phase_base_cyc: np.ndarray
    lli_rover: np.ndarray
    lli_base: np.ndarray
    el_deg: np.ndarray
    pos_sv_rover_ecef_m: np.ndarray
    pos_sv_base_ecef_m: np.ndarray
    base_pos_ecef_m: np.ndarray
    snr_rover_dbhz: np.ndarray | None = None
    doppler_rover_hz: np.ndarray | None = None
    truth_pos_ecef_m: np.ndarray | None = None
    truth_sd_ambiguity: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.time_ns = np.asarray(self.time_ns, dtype=np.int64)
        if self.time_ns.ndim != 1 or self.time_ns.size == 0:
            raise ValueError(f"time_ns must be a non-empty vector of epochs, got shape {self.time_ns.shape}")
        if np.any(np.diff(self.time_ns) <= 0):
            raise ValueError("epochs (time_ns) must be strictly increasing")
        n = self.time_ns.size
        self.sv = np.asarray(self.sv, dtype=str)
        s = self.sv.size
        self.system = as_array("system", self.system, shape=(s,), dtype=np.int64)
        self.wavelength_m = as_array("wavelength_m", self.wavelength_m, shape=(s,))
        # (N epochs, S satellites); NaN = not observed
        for name in ("pr_rover_m", "pr_base_m", "phase_rover_cyc", "phase_base_cyc", "el_deg"):
            setattr(self, name, as_array(name, getattr(self, name), shape=(n, s), finite=False))
        for name in ("lli_rover", "lli_base"):
            v = as_array(name, getattr(self, name), shape=(n, s), finite=False)
            setattr(self, name, np.nan_to_num(v, nan=0.0).astype(np.int64))
        for name in ("pos_sv_rover_ecef_m", "pos_sv_base_ecef_m"):
            setattr(self, name, as_array(name, getattr(self, name), shape=(n, s, 3), finite=False))
        self.base_pos_ecef_m = as_array("base_pos_ecef_m", self.base_pos_ecef_m, shape=(3,))

    @property
    def n_epochs(self) -> int:
        return int(self.time_ns.size)

    @property
    def n_sv(self) -> int:
        return int(self.sv.size)

    @property
    def t_s(self) -> np.ndarray:
        return (self.time_ns - self.time_ns[0]).astype(float) * 1e-9

    @property
    def week(self) -> np.ndarray:
        return self.time_ns // (604_800 * 10 ** 9)

    @property
    def tow_s(self) -> np.ndarray:
        return (self.time_ns % (604_800 * 10 ** 9)).astype(float) * 1e-9

    def usable(self, elevation_mask_deg: float = 15.0) -> np.ndarray:
        """(N, S) bool: code and phase at both receivers, satellite above the mask at the rover."""
        return (np.isfinite(self.pr_rover_m) & np.isfinite(self.pr_base_m) & np.isfinite(self.phase_rover_cyc)
                & np.isfinite(self.phase_base_cyc) & (self.el_deg >= elevation_mask_deg))

    def select_epochs(self, start: int, stop: int) -> "RtkMeasurements":
        """Epochs start..stop-1 as a new set."""
        if not (0 <= start < stop <= self.n_epochs):
            raise ValueError(f"epoch range must satisfy 0 <= start < stop <= {self.n_epochs}, got {start}, {stop}")
        sl = slice(start, stop)
        ch = {name: getattr(self, name)[sl] for name in
              ("time_ns", "pr_rover_m", "pr_base_m", "phase_rover_cyc", "phase_base_cyc", "lli_rover", "lli_base",
               "el_deg", "pos_sv_rover_ecef_m", "pos_sv_base_ecef_m", "snr_rover_dbhz", "doppler_rover_hz",
               "truth_pos_ecef_m", "truth_sd_ambiguity") if getattr(self, name) is not None}
        return replace(self, **ch)


# ---- differences -------------------------------------------------------------------------------

def single_difference(rover, base):
    """SD = rover - base, per satellite (any matching shapes; NaN where either is missing)."""
    return np.asarray(rover, dtype=float) - np.asarray(base, dtype=float)


def reference_satellites(system, el_deg) -> dict:
    """Reference satellite of each constellation: the highest one. system (m,), el_deg (m,) of the
    satellites in use; returns {constellation code: index into those arrays}."""
    system = np.asarray(system)
    el = np.asarray(el_deg, dtype=float)
    refs = {}
    for sys_ in np.unique(system):
        idx = np.flatnonzero(system == sys_)
        refs[int(sys_)] = int(idx[np.argmax(el[idx])])
    return refs


def dd_operator(system, ref: dict):
    """Double-difference operator D (m - n_sys_with_ref, m): row i is +1 at satellite `others[i]`
    and -1 at the reference of its constellation. Constellations with one satellite give no row.
    Returns D and others (the satellite index of each row)."""
    system = np.asarray(system)
    m = system.size
    others = [i for i in range(m) if ref.get(int(system[i])) != i and int(system[i]) in ref]
    D = np.zeros((len(others), m))
    for row, i in enumerate(others):
        D[row, i] = 1.0
        D[row, ref[int(system[i])]] = -1.0
    return D, np.asarray(others, dtype=np.int64)


def double_difference(sd, D):
    """DD = D @ SD (sd (m,) single differences of the satellites in use)."""
    return np.asarray(D, dtype=float) @ np.asarray(sd, dtype=float)


def sigma_elevation_m(sigma_m: float, el_deg):
    """1-sigma of one receiver's undifferenced measurement, RTKLIB's elevation model:
    sigma^2 = sigma_m^2 (1 + 1 / sin^2 el) (sigma_m: the zenith term and the elevation term alike)."""
    s = np.sin(np.radians(np.clip(np.asarray(el_deg, dtype=float), 1.0, 90.0)))
    return sigma_m * np.sqrt(1.0 + 1.0 / s ** 2)


def dd_covariance(D, sigma_sd_m):
    """Covariance of the DDs: D diag(sigma_sd^2) D^T (correlated through the reference satellite).
    sigma_sd_m (m,): 1-sigma of each satellite's single difference (sqrt(2) times one receiver's,
    for equal receivers)."""
    s = np.asarray(sigma_sd_m, dtype=float)
    return (np.asarray(D) * s ** 2) @ np.asarray(D).T


def sd_ranges(meas: RtkMeasurements, k: int, idx, pos_rover_ecef_m):
    """Single-differenced geometric ranges rho_rover - rho_base [m] of satellites idx at epoch k,
    and the Jacobian with respect to the rover position (m, 3)."""
    r_r, J, _ = geometric_range(np.asarray(pos_rover_ecef_m, dtype=float), meas.pos_sv_rover_ecef_m[k, idx])
    r_b, _, _ = geometric_range(meas.base_pos_ecef_m, meas.pos_sv_base_ecef_m[k, idx])
    return r_r - r_b, J


# ---- code-only DD position (start values, and the cycle-slip test) -------------------------------

def dd_code_position(meas: RtkMeasurements, k: int, idx, x0=None, *, iterations: int = 6):
    """Rover position [m] from the DD pseudoranges of epoch k alone (course_lib.optim.gauss_newton,
    equal weights, at most `iterations` steps).

    idx: the satellites in use (at least 4, with at least 3 DDs). Raises ValueError otherwise."""
    idx = np.asarray(idx, dtype=np.int64)
    ref = reference_satellites(meas.system[idx], meas.el_deg[k, idx])
    D, _ = dd_operator(meas.system[idx], ref)
    if idx.size < 4 or D.shape[0] < 3:
        raise ValueError(f"epoch {k}: fewer than 4 common satellites ({idx.size}) for an RTK position")
    z = D @ single_difference(meas.pr_rover_m[k, idx], meas.pr_base_m[k, idx])
    x = np.array(meas.base_pos_ecef_m if x0 is None else x0, dtype=float)

    def residual(p):
        return D @ sd_ranges(meas, k, idx, p)[0] - z

    def jacobian(p):
        return D @ sd_ranges(meas, k, idx, p)[1]

    # a start position within a few km converges in a few steps; decimetres suffice for a start value
    return optim.gauss_newton(residual, jacobian, x, max_iter=iterations, tol=1e-9, check_jacobian=False).x


def dd_code_positions(meas: RtkMeasurements, elevation_mask_deg: float = 15.0) -> np.ndarray:
    """DGNSS: the DD code position of every epoch on its own (dd_code_position), (N, 3) [m], NaN
    where an epoch has too few common satellites or DDs."""
    use = meas.usable(elevation_mask_deg)
    out = np.full((meas.n_epochs, 3), np.nan)
    for k in range(meas.n_epochs):
        try:
            out[k] = dd_code_position(meas, k, np.flatnonzero(use[k]))
        except ValueError:
            pass
    return out


def _max_normalized(A, y, sig) -> float:
    """Largest |residual| / sigma of the weighted least-squares fit of y (rows of A, 1-sigma sig)."""
    sol = np.linalg.lstsq(A / sig[:, None], y / sig, rcond=None)[0]
    return float(np.max(np.abs(y - A @ sol) / sig))


def _leave_one_out(A, y, sig, n_sigma) -> np.ndarray:
    """Rows kept (bool) after removing, one at a time, the row whose removal best explains the
    others, while some normalized residual exceeds n_sigma."""
    keep = np.ones(y.size, bool)
    while keep.sum() > A.shape[1]:
        if _max_normalized(A[keep], y[keep], sig[keep]) <= n_sigma:
            break
        cand = np.flatnonzero(keep)
        trial = [(_max_normalized(A[keep & (np.arange(y.size) != c)], y[keep & (np.arange(y.size) != c)],
                                  sig[keep & (np.arange(y.size) != c)]), c) for c in cand]
        keep[min(trial)[1]] = False
    return keep


def slip_sigma_m(sigma_phase_m: float, el_deg, receivers: int = 2):
    """1-sigma [m] of the time-differenced phase of one satellite between two epochs: two epochs of
    `receivers` receivers' phase (2: a single difference rover - base; 1: the rover alone), each
    with the elevation model sigma_elevation_m: sqrt(2 receivers) sigma_el(el)."""
    return np.sqrt(2.0 * receivers) * sigma_elevation_m(sigma_phase_m, el_deg)


def detect_cycle_slips(meas: RtkMeasurements, *, elevation_mask_deg: float = 15.0, n_sigma: float = 5.0,
                       sigma_phase_m: float = 0.003, sigma_doppler_hz: float = 0.1, positions_ecef_m=None):
    """Cycle slips per (epoch, satellite): (N, S) bool, True where a new ambiguity starts.

    Sources, each with a threshold from the phase noise model (sigma_phase_m per receiver at the
    zenith, the elevation model sigma_elevation_m, the time between epochs):
    (1) the RINEX loss-of-lock bit (bit 0 of LLI) at the rover or the base;
    (2) a satellite that was not usable at the previous epoch (a new arc);
    (3) where the rover has Doppler at both epochs (doppler_rover_hz, RINEX sign: D = -dphi/dt):
        phase minus integrated Doppler, per satellite and on its own,
            y = lambda (phi_k - phi_{k-1} + (D_{k-1} + D_k) dt / 2)    [m],
        less its median over the satellites (the receiver clock, common to all), a slip where
        |y| > n_sigma sqrt(2 sigma_el^2 + (lambda sigma_doppler_hz dt)^2 / 2). The
        Doppler follows the carrier (reflections included), so multipath that moves the phase
        smoothly moves the Doppler too and raises no alarm. The base (static, its position known)
        gets the time-differenced phase test of (4) on its own;
    (4) elsewhere, a jump of the time-differenced single-difference phase: between epochs k-1 and k,
            Delta(lambda SD phi) - Delta(SD rho(p_k)) = -u . dp + dc + lambda Delta N
        is fitted for dp (3) and one clock change per constellation by weighted least squares
        (1-sigma slip_sigma_m(sigma_phase_m, el)); while a normalized residual exceeds n_sigma,
        the satellite whose removal best explains the others is flagged (leave one out).
    positions_ecef_m (N, 3): approximate rover positions (default: DD code solutions per epoch).
    """
    use = meas.usable(elevation_mask_deg)
    slip = ((meas.lli_rover & LLI_SLIP) | (meas.lli_base & LLI_SLIP)).astype(bool) & use
    slip[1:] |= use[1:] & ~use[:-1]
    slip[0] |= use[0]
    lam = meas.wavelength_m[None, :]
    sd_phi = lam * single_difference(meas.phase_rover_cyc, meas.phase_base_cyc)
    dop = meas.doppler_rover_hz
    t = meas.t_s
    base_m = lam * meas.phase_base_cyc
    for k in range(1, meas.n_epochs):
        idx = np.flatnonzero(use[k] & use[k - 1] & ~slip[k])
        if idx.size == 0:
            continue
        dt = t[k] - t[k - 1]
        el = meas.el_deg[k, idx]
        has_dop = np.zeros(idx.size, bool) if dop is None else np.isfinite(dop[k, idx]) & np.isfinite(dop[k - 1, idx])
        if has_dop.sum() >= 3:
            i = idx[has_dop]
            lam_i = meas.wavelength_m[i]
            y = lam_i * (meas.phase_rover_cyc[k, i] - meas.phase_rover_cyc[k - 1, i]
                         + 0.5 * (dop[k - 1, i] + dop[k, i]) * dt)
            y -= np.median(y)  # the receiver clock's part, common to all satellites
            sig = np.sqrt(slip_sigma_m(sigma_phase_m, el[has_dop], 1) ** 2 + 0.5 * (lam_i * sigma_doppler_hz * dt) ** 2)
            slip[k, i[np.abs(y) > n_sigma * sig]] = True
            # the base alone: static at a known position, one clock change per constellation
            r_k = geometric_range(meas.base_pos_ecef_m, meas.pos_sv_base_ecef_m[k, i])[0]
            r_k1 = geometric_range(meas.base_pos_ecef_m, meas.pos_sv_base_ecef_m[k - 1, i])[0]
            yb = (base_m[k, i] - base_m[k - 1, i]) - (r_k - r_k1)
            systems = np.unique(meas.system[i])
            A = (meas.system[i][:, None] == systems[None, :]).astype(float)
            sb = slip_sigma_m(sigma_phase_m, meas.el_deg[k, i], 1)
            if i.size > A.shape[1]:
                keep = _leave_one_out(A, yb, sb, n_sigma)
                slip[k, i[~keep]] = True
            idx = idx[~has_dop]
            el = el[~has_dop]
        if idx.size < 5:
            continue
        if positions_ecef_m is not None:
            p = np.asarray(positions_ecef_m[k], dtype=float)
        else:
            try:
                p = dd_code_position(meas, k, np.flatnonzero(use[k]))
            except (ValueError, np.linalg.LinAlgError):
                continue
        rk, J = sd_ranges(meas, k, idx, p)
        rk1, _ = sd_ranges(meas, k - 1, idx, p)
        y = (sd_phi[k, idx] - sd_phi[k - 1, idx]) - (rk - rk1)
        systems = np.unique(meas.system[idx])
        A = np.hstack([J, (meas.system[idx][:, None] == systems[None, :]).astype(float)])
        keep = _leave_one_out(A, y, slip_sigma_m(sigma_phase_m, el), n_sigma)
        slip[k, idx[~keep]] = True
    return slip
