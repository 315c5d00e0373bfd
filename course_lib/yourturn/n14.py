"""Exercises of notebooks/14_real_urban_canyon.ipynb."""
import numpy as np

from .core import choice, numeric

C_MPS = 299_792_458.0


numeric(
    "14.clock_jump_m", "what a receiver clock jump adds to every pseudorange",
    solve=lambda jump_ms: C_MPS * jump_ms * 1e-3, unit="m", rtol=1e-6,
    mistakes=lambda expected, jump_ms: [
        (C_MPS * jump_ms * 1e-6, "that is c times a microsecond, or the right size in km: 1 ms = 1e-3 s, and the unit is metres"),
        (C_MPS * jump_ms, "that is c times one second per millisecond: convert ms to s (1e-3)"),
        (C_MPS * jump_ms * 1e-9, "that is c times a nanosecond: 1 ms = 1e-3 s"),
        (jump_ms * 1e-3 / C_MPS, "multiply the time by c, do not divide"),
    ],
    idea=("A receiver clock error shows in every pseudorange as a distance: the time error times "
          "the speed of light. Mind the unit of the jump."),
    gap=("delta rho = c * __ (the jump in seconds)."),
    example=lambda: dict(jump_ms=1.0))


numeric(
    "14.b1i_iono_factor", "the factor from the GPS L1 Klobuchar delay to BeiDou B1I",
    solve=lambda f_l1_mhz, f_b1i_mhz: (f_l1_mhz / f_b1i_mhz) ** 2, rtol=1e-6,
    mistakes=lambda expected, f_l1_mhz, f_b1i_mhz: [
        ((f_b1i_mhz / f_l1_mhz) ** 2, "upside down: the delay grows at the lower frequency, so the factor is above 1"),
        (f_l1_mhz / f_b1i_mhz, "the ionospheric delay scales with 1/f^2, not 1/f"),
        (f_b1i_mhz / f_l1_mhz, "the delay scales with 1/f^2 and grows at the lower frequency"),
    ],
    idea=("§2: the first-order ionospheric delay falls with the square of the carrier frequency; "
          "the Klobuchar model gives it for GPS L1."),
    gap=("I_B1I / I_L1 = (f___ / f___)^2."),
    example=lambda: dict(f_l1_mhz=1575.42, f_b1i_mhz=1561.098))


def _gogps(el_deg, cn0_dbhz, sigma0_m, *, square_sin=True, sqrt=True, radians=True):
    el = np.radians(el_deg) if radians else el_deg
    S, T, F, A, a = cn0_dbhz, 50.0, 10.0, 30.0, 30.0
    q = (1.0 / (np.sin(el) ** 2 if square_sin else np.sin(el)) * 10.0 ** (-(S - T) / a)
         * ((A / 10.0 ** (-(F - T) / a) - 1.0) * (S - T) / (F - T) + 1.0))
    return float(sigma0_m * (np.sqrt(q) if sqrt else q))


numeric(
    "14.gogps_sigma", "the goGPS pseudorange sigma of one signal",
    solve=lambda el_deg, cn0_dbhz, sigma0_m: _gogps(el_deg, cn0_dbhz, sigma0_m), unit="m", rtol=1e-4,
    mistakes=lambda expected, el_deg, cn0_dbhz, sigma0_m: [
        (_gogps(el_deg, cn0_dbhz, sigma0_m, sqrt=False), "q is a variance factor, not a sigma factor"),
        (_gogps(el_deg, cn0_dbhz, sigma0_m, square_sin=False), "the elevation term of q is squared"),
        (_gogps(el_deg, cn0_dbhz, sigma0_m, radians=False), "sin() takes radians: convert the elevation from degrees"),
    ],
    idea=("§2 gives goGPS's weighting formula q(el, S): evaluate it for this signal, then "
          "remember whether q is a variance or a sigma factor."),
    gap=("sigma = sigma0 * __(q), with 1 / sin^2(el) and the C/N0 terms of the formula (T = 50, F"
         " = 10, A = 30, a = 30)."),
    example=lambda: dict(el_deg=45.0, cn0_dbhz=30.0, sigma0_m=1.0))


choice(
    "14.fair_baseline", "the fair baseline for batch FGO",
    answer="EKF + RTS", accept=("ekf+rts", "rts", "rts smoother", "ekf rts", "ekf with rts", "the ekf's rts smoother"),
    explanations={
        "ekf": "the EKF is a filter: against a smoother it measures mostly the value of future data",
        "sliding window": "the newest state of each window only sees the past: a filter as well",
        "wls": "WLS uses one epoch at a time and no motion model",
    },
    idea=("Batch FGO is a smoother: compare a smoother with a smoother, built on the same models."),
    gap=("the EKF's smoothed counterpart is the __ smoother."))
