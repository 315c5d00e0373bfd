"""Seeded RTK scenarios: carrier phase for the canyon rover of course_lib.scenarios, and a base (floor 3).

The rover is a :func:`course_lib.scenarios.build` scenario (drive, canyon, GPS + BeiDou); this adds,
per (epoch, satellite), with the same seed always giving the same data:

- carrier phase  lambda phi = rho + b_sys + T - I + lambda N + e_phi  [m], with an integer
  ambiguity N per arc (a new one whenever a satellite is tracked again, flagged by LLI), phase
  noise sigma_phase_m sqrt(1 + 1/sin^2 el) (millimetres), phase multipath
  phase_multipath_m / sin(el) correlated over 20 s, and on NLOS rows the reflection's excess path
  (the mean of the code's NLOS error over each NLOS episode: the path changes slowly, the code's
  tracking noise does not reach the carrier; a reflection appearing or leaving is a phase jump);
- cycle slips inside arcs: per epoch with probability slip_prob on NLOS rows and slip_prob / 10 on
  LOS rows, a jump of 1 to 10 cycles, flagged by LLI with probability slip_lli_prob (the others
  must be found from the phase);
- a static base station baseline_m east of the start, in the open (no buildings), tracking every
  satellite above the mask, with code noise sigma_base_pr_m sqrt(1 + 1/sin^2 el);
- the rover's Doppler (doppler: bool), the rate of its carrier phase as the tracking loop sees it
  (multipath included; slips, white noise and the jumps of reflections appearing or leaving not),
  with sigma_doppler_hz of noise;
- static=True: the receiver stands still at the canyon drive's start (the paper's static test):
  the same buildings, a sky that changes only as the satellites move;
- residual ionosphere and troposphere of the rover relative to the base that grow with the
  baseline: iono_ppm and tropo_ppm times the baseline, mapped with 1/sin(el) and varying slowly
  (+-30 %); ionosphere delays code and advances phase.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import geodesy
from .gnss import BDS, C_MPS
from .rtk.measurements import FREQ_L1_HZ, RtkMeasurements, sigma_elevation_m
from .scenarios import Scenario, build, satellites_at_transmit

__all__ = ["RtkScenario", "rtk_scenario", "FREQ_B1I_HZ", "TABLE2_PAPER", "plant_slips", "slip_rates"]

FREQ_B1I_HZ = 1561.098e6
"""BeiDou B1I carrier frequency [Hz]."""
TABLE2_PAPER = {"RTK-EKF": dict(mean_m=2.01, std_m=0.67, max_m=3.53, fix_rate=0.044),
                "RTK-FGO": dict(mean_m=0.64, std_m=0.40, max_m=1.70, fix_rate=0.038)}
"""Table 2 of Wen & Hsu (ICRA 2021): RTK in a Hong Kong urban canyon (static test)."""

_GPS_WEEK = 2051


@dataclass
class RtkScenario:
    """rtk: the RtkMeasurements (truth filled); rover: the underlying canyon Scenario; baseline_m."""

    rtk: RtkMeasurements
    rover: Scenario
    baseline_m: float


def _ar1(rng, n, m, dt, tau):
    from scipy.signal import lfilter
    phi = np.exp(-dt / tau)
    w = rng.standard_normal((n, m))
    w[0] /= np.sqrt(1 - phi ** 2)
    return lfilter([np.sqrt(1 - phi ** 2)], [1.0, -phi], w, axis=0)


def _rover_ambiguities(rng, tracked, nlos, slip_prob: float, slip_lli_prob: float):
    """The rover's integer ambiguities (N, S): one per arc, cycle slips inside arcs (ten times likelier
    where the signal is reflected), and the LLI flags of arc starts and of the slips the receiver saw."""
    N, S = tracked.shape
    starts = tracked & ~np.vstack([np.zeros((1, S), bool), tracked[:-1]])
    slip_p = np.where(nlos, slip_prob, slip_prob / 10.0)
    slips = tracked & ~starts & (rng.random((N, S)) < slip_p)
    jump = rng.integers(1, 11, (N, S)) * rng.choice([-1, 1], (N, S))
    new_n = rng.integers(-2_000_000, 2_000_000, (N, S)).astype(float)
    n_r = np.zeros((N, S))
    cur = np.zeros(S)
    for k in range(N):
        cur = np.where(starts[k], new_n[k], cur)
        cur = np.where(slips[k], cur + jump[k], cur)
        n_r[k] = cur
    lli = (starts | (slips & (rng.random((N, S)) < slip_lli_prob))).astype(np.int64)
    return n_r, slips, lli


def _base_receiver(rng, sc, t, baseline_m: float, sigma_base_pr_m: float, sigma_phase_m: float, lam):
    """The base: static, open sky, baseline_m east of the rover's start; its position, the satellites
    at its transmit times, which it sees, its ambiguities, code (m) and phase (cycles)."""
    const = sc.constellation
    N, S = t.size, const.n_sv
    lla0 = geodesy.ecef_to_lla(sc.trajectory.pos_ecef_m[0])
    p_b = geodesy.enu_to_ecef(np.array([baseline_m, 0.0, 0.0]), lla0)
    pos_sv_b, _ = satellites_at_transmit(const, t, np.broadcast_to(p_b, (N, 3)))
    el_b, _ = geodesy.elevation_azimuth(p_b[None, None, :], pos_sv_b)
    seen_b = el_b >= sc.config.elevation_mask_deg
    r_b = _sagnac_range(p_b, pos_sv_b)
    clk_b = rng.uniform(-1e4, 1e4) + np.cumsum(rng.standard_normal(N)) * 0.1
    n_b = rng.integers(-2_000_000, 2_000_000, S).astype(float)
    pr_b = np.where(seen_b, r_b + clk_b[:, None] + sigma_elevation_m(sigma_base_pr_m, el_b)
                    * rng.standard_normal((N, S)), np.nan)
    ph_b = np.where(seen_b, (r_b + clk_b[:, None] + sigma_elevation_m(sigma_phase_m, el_b)
                             * rng.standard_normal((N, S))) / lam + n_b, np.nan)
    return p_b, pos_sv_b, seen_b, n_b, pr_b, ph_b


def rtk_scenario(seed: int = 2021, *, duration_s: float = 300.0, baseline_m: float = 1000.0, canyon: bool = True,
                 sigma_phase_m: float = 0.003, phase_multipath_m: float = 0.005, slip_prob: float = 0.02,
                 slip_lli_prob: float = 0.7, iono_ppm: float = 1.0, tropo_ppm: float = 0.5,
                 sigma_base_pr_m: float = 0.3, sigma_doppler_hz: float = 0.05, doppler: bool = True,
                 static: bool = False, **overrides) -> RtkScenario:
    """Rover (course_lib.scenarios.build, any of its overrides) + base + carrier phase, see the module
    docstring. Returns an RtkScenario whose `rtk` feeds course_lib.rtk.rtk_ekf / rtk_fgo."""
    if not (baseline_m > 0):
        raise ValueError(f"baseline_m must be positive, got {baseline_m!r}")
    if static:
        overrides = {**overrides, "trajectory": "static"}
    sc = build(seed, duration_s=duration_s, canyon=canyon, **overrides)
    m, const = sc.meas, sc.constellation
    rng = np.random.default_rng([int(seed) % (2 ** 63), 1500])
    N, S = m.n_epochs, const.n_sv
    t = m.t_s
    dt = float(t[1] - t[0]) if N > 1 else 1.0
    col = {name: j for j, name in enumerate(const.sv)}
    sj = np.array([col[s] for s in m.sv], dtype=np.int64)
    ep = m.epoch
    grid = lambda rows, fill=np.nan: _scatter(N, S, ep, sj, rows, fill)
    lam = np.where(const.system == BDS, C_MPS / FREQ_B1I_HZ, C_MPS / FREQ_L1_HZ)
    el_r = grid(m.el_deg)
    tracked = np.isfinite(el_r)
    sin_r = np.sin(np.radians(np.clip(np.nan_to_num(el_r, nan=90.0), 5.0, 90.0)))
    # rover: code from the scenario + residual atmosphere; phase from the same true range
    cols = np.clip(np.searchsorted(m.systems, const.system), 0, m.systems.size - 1)
    bias = m.truth_clock_bias_m[:, cols] if m.truth_clock_bias_m is not None else np.zeros((N, S))
    err_pr = grid(m.truth_pr_error_m)
    rng_true = grid(m.pr_m) - bias - err_pr
    scale = baseline_m * 1e-6 / sin_r
    d_iono = iono_ppm * scale * (1.0 + 0.3 * _ar1(rng, N, S, dt, 120.0))
    d_tropo = tropo_ppm * scale * (1.0 + 0.3 * _ar1(rng, N, S, dt, 300.0))
    nlos = grid(m.truth_nlos.astype(float), 0.0) > 0
    e_nlos = _run_means(np.where(nlos, err_pr, 0.0), nlos)
    e_white = sigma_elevation_m(sigma_phase_m, np.nan_to_num(el_r, nan=90.0)) * rng.standard_normal((N, S))
    e_mp = phase_multipath_m / sin_r * _ar1(rng, N, S, dt, 20.0)
    e_phi = e_white + e_mp + e_nlos
    n_r, slips, lli = _rover_ambiguities(rng, tracked, nlos, slip_prob, slip_lli_prob)
    pr_r = np.where(tracked, rng_true + bias + err_pr + d_tropo + d_iono, np.nan)
    # Doppler from the carrier loop: the rate of the phase without its slips, white noise and the
    # jumps where a reflection appears or leaves (multipath included), RINEX sign D = -dphi/dt,
    # plus sigma_doppler_hz noise
    phase_clean = np.where(tracked, (rng_true + bias + d_tropo - d_iono + e_mp) / lam, np.nan)
    dop_r = (-np.gradient(phase_clean, t, axis=0, edge_order=2) if N > 2 else np.full((N, S), np.nan)) \
        + sigma_doppler_hz * rng.standard_normal((N, S))
    ph_r = np.where(tracked, (rng_true + bias + d_tropo - d_iono + e_phi) / lam + n_r, np.nan)
    p_b, pos_sv_b, seen_b, n_b, pr_b, ph_b = _base_receiver(rng, sc, t, baseline_m, sigma_base_pr_m, sigma_phase_m,
                                                            lam)
    pos_sv_r = np.full((N, S, 3), np.nan)
    pos_sv_r[ep, sj] = m.pos_sv_ecef_m
    tow = m.tow_s if np.all(np.isfinite(m.tow_s)) else t
    time_ns = np.round((_GPS_WEEK * 604_800.0 + tow) * 1e9).astype(np.int64)
    rtk = RtkMeasurements(
        time_ns=time_ns, sv=const.sv, system=const.system, wavelength_m=lam, pr_rover_m=pr_r, pr_base_m=pr_b,
        phase_rover_cyc=ph_r, phase_base_cyc=ph_b, lli_rover=lli, lli_base=np.zeros((N, S), np.int64),
        el_deg=el_r, pos_sv_rover_ecef_m=pos_sv_r, pos_sv_base_ecef_m=pos_sv_b, base_pos_ecef_m=p_b,
        snr_rover_dbhz=grid(m.cn0_dbhz), doppler_rover_hz=dop_r if doppler else None, truth_pos_ecef_m=sc.trajectory.pos_ecef_m,
        truth_sd_ambiguity=np.where(tracked & seen_b, n_r - n_b[None, :], np.nan),
        meta={"source": "course_lib.scenarios_rtk", "seed": int(seed), "baseline_m": float(baseline_m),
              "truth_slips": slips, "truth_nlos": nlos})
    return RtkScenario(rtk, sc, float(baseline_m))


def _run_means(x, mask):
    """Per column, each run of consecutive True rows of mask replaced by the mean of x over that
    run (0 elsewhere): one reflection geometry per NLOS episode, its excess path the code's mean
    NLOS error (the code's white noise averages out; it does not reach the carrier)."""
    out = np.zeros_like(x)
    for j in range(x.shape[1]):
        m = mask[:, j]
        if not m.any():
            continue
        edges = np.flatnonzero(np.diff(np.r_[0, m.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            out[a:b, j] = x[a:b, j].mean()
    return out


def _scatter(N, S, ep, sj, rows, fill):
    out = np.full((N, S), fill, dtype=float)
    out[ep, sj] = rows
    return out


def _sagnac_range(p_rx, pos_sv):
    """Exact range from satellites (ECEF of transmit time) to a receiver: rotate the satellite by
    the Earth's turn during the flight, then take the distance (consistent with
    course_lib.gnss.geometric_range to millimetres)."""
    from .gnss import OMEGA_E_RADPS
    r = np.linalg.norm(pos_sv - p_rx, axis=-1)
    for _ in range(2):
        a = OMEGA_E_RADPS * r / C_MPS
        ca, sa = np.cos(a), np.sin(a)
        x, y = pos_sv[..., 0], pos_sv[..., 1]
        rot = np.stack([ca * x + sa * y, -sa * x + ca * y, pos_sv[..., 2]], axis=-1)
        r = np.linalg.norm(rot - p_rx, axis=-1)
    return r


def plant_slips(meas: RtkMeasurements, cycles, *, n: int = 20, seed: int = 0, elevation_mask_deg: float = 15.0):
    """A copy of meas with n slips of `cycles` cycles (int, or a sequence drawn from per slip, random
    sign) planted in the rover's phase at random usable rows inside arcs, without LLI; returns
    (meas with the slips, (N, S) bool where they are). Seeded: the same seed plants the same slips."""
    from dataclasses import replace
    rng = np.random.default_rng([int(seed), 1616])
    use = meas.usable(elevation_mask_deg)
    cand = use.copy()
    cand[0] = False
    cand[1:] &= use[:-1]
    rows = np.argwhere(cand)
    pick = rows[rng.choice(rows.shape[0], size=min(n, rows.shape[0]), replace=False)]
    size = rng.choice(np.atleast_1d(cycles), pick.shape[0]) * rng.choice([-1, 1], pick.shape[0])
    phase = meas.phase_rover_cyc.copy()
    where = np.zeros(use.shape, bool)
    for (k, s), c in zip(pick, size):
        phase[k:, s] += c
        where[k, s] = True
    return replace(meas, phase_rover_cyc=phase), where


def slip_rates(meas: RtkMeasurements, found, true_slips, *, elevation_mask_deg: float = 15.0) -> dict:
    """The slip detector's rates: false_alarm = flags on clean rows / clean rows, clean meaning usable
    at k-1 and k, no slip, no LLI, and (simulated data) no NLOS switch between k-1 and k; missed =
    slips not flagged / slips; also the flags at NLOS switches (a reflection appearing or leaving
    moves the phase by a non-integer jump: a new ambiguity there is no false alarm) and the
    counts."""
    use = meas.usable(elevation_mask_deg)
    pair = use.copy()
    pair[0] = False
    pair[1:] &= use[:-1]
    lli = ((meas.lli_rover | meas.lli_base) & 1).astype(bool)
    true_slips = np.asarray(true_slips, bool) & use
    nlos = meas.meta.get("truth_nlos")
    switch = np.zeros(use.shape, bool)
    if nlos is not None:
        switch[1:] = nlos[1:] != nlos[:-1]
    clean = pair & ~lli & ~true_slips & ~switch
    found = np.asarray(found, bool)
    n_sw = int((pair & ~lli & ~true_slips & switch).sum())
    return dict(false_alarm=float((found & clean).sum() / max(clean.sum(), 1)),
                missed=float((true_slips & ~found).sum() / max(true_slips.sum(), 1)),
                missed_without_lli=float((true_slips & ~lli & ~found).sum() / max((true_slips & ~lli).sum(), 1)),
                flagged_at_nlos_switch=float((found & switch & pair & ~lli & ~true_slips).sum() / max(n_sw, 1)),
                n_clean=int(clean.sum()), n_slips=int(true_slips.sum()), n_slips_without_lli=int((true_slips & ~lli).sum()))
