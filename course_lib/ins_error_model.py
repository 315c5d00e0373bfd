"""The INS error-state model of the local-level mechanization on the rotating Earth (floor 2a).

Groves (2013), ch. 14.2, for the kit's local-level ENU mechanization (course_lib.ins,
local_level_step), with the error state, estimate minus truth,

    dx = [dp (3) m ENU, dv (3) m/s ENU, psi (3) rad, db_a (3) m/s^2, db_g (3) rad/s],
    C_b^n(estimate) = (I + [psi]_x) C_b^n(true),   dp_E = (R_E + h) cos L dlambda, dp_N = (R_N + h) dL,

and its continuous-time dynamics dx' = F dx, F from differentiating the mechanization
    v' = C f - (2 w_ie + w_en) x v + [0, 0, -g(L, h)],   C' = C [w_ib]_x - [w_in]_x C:

    psi' = -w_in x psi - d w_in - C db_g                        (Earth and transport rate)
    dv'  = -[f_n]_x psi - C db_a + [v]_x (2 d w_ie + d w_en) - (2 w_ie + w_en) x dv + dg   (Coriolis, gravity)
    dp'  = dv + (transport of the metric: terms in v / R)
    db'  = -db / tau                                            (Gauss-Markov; tau = inf: random walk)

with d w_ie = Omega [0, -sin L, cos L] dL, d w_en from dv, dL and dh, dg = -(dg/dh) dh (the free-air
gradient of course_lib.imu.normal_gravity). The radii's change with latitude (of order e^2) is
neglected, as in Groves. ``terms`` drops Earth terms for comparison: without "earth_rate",
"transport_rate", "coriolis", "gravity" and with v = 0 it is the flat-Earth matrix of
course_lib.gnss_ins.error_state_matrix. Tested against finite differences of the mechanization
in tests/test_ins_error_model.py.
"""
from __future__ import annotations

import math

import numpy as np

from ._validate import as_array, as_vector
from .imu import EARTH_RATE_RADPS
from .ins import radii_of_curvature
from .rotations import skew

__all__ = ["ERROR_TERMS", "error_state_matrix_earth"]

ERROR_TERMS = ("earth_rate", "transport_rate", "coriolis", "gravity")
_FREE_AIR_MPS2_PER_M = 3.086e-6  # -dg/dh of course_lib.imu.normal_gravity


def error_state_matrix_earth(lat_rad: float, h_m: float, vel_enu_mps, R_nb, f_body_mps2, *,
                             tau_accel_s: float = math.inf, tau_gyro_s: float = math.inf,
                             terms=ERROR_TERMS) -> np.ndarray:
    """The 15 x 15 continuous error-state matrix F (module docstring) at latitude lat_rad, height
    h_m [m], velocity vel_enu_mps (3,) [m/s] in the local ENU frame, attitude R_nb = C_b^n (3, 3),
    specific force f_body_mps2 (3,) [m/s^2]; tau_*_s: Gauss-Markov correlation times of the bias
    errors [s] (inf: random walk, db' = 0)."""
    ve, vn, vu = as_vector("vel_enu_mps", vel_enu_mps, 3)
    R = as_array("R_nb", R_nb, shape=(3, 3))
    f_n = R @ as_vector("f_body_mps2", f_body_mps2, 3)
    unknown = set(terms) - set(ERROR_TERMS)
    if unknown:
        raise ValueError(f"unknown error-model terms {sorted(unknown)}; choose from {ERROR_TERMS}")
    for name, tau in (("tau_accel_s", tau_accel_s), ("tau_gyro_s", tau_gyro_s)):
        if not tau > 0:
            raise ValueError(f"{name} must be a positive time [s] (math.inf for a random walk), got {tau!r}")
    L, h = float(lat_rad), float(h_m)
    sL, cL, tL = math.sin(L), math.cos(L), math.tan(L)
    RN, RE = radii_of_curvature(L)
    rn, re = RN + h, RE + h
    er, tr, co = ("earth_rate" in terms), ("transport_rate" in terms), ("coriolis" in terms)
    Om = EARTH_RATE_RADPS
    w_ie = Om * np.array([0.0, cL, sL])
    w_en = np.array([-vn / rn, ve / re, ve * tL / re])
    # derivatives of w_ie, w_en with respect to [dp (3), dv (3)] (dL = dp_N / rn, dh = dp_U)
    D_ie = np.zeros((3, 6))
    D_ie[:, 1] = Om * np.array([0.0, -sL, cL]) / rn
    D_en = np.zeros((3, 6))
    D_en[:, 1] = np.array([0.0, 0.0, ve / (cL * cL) / re]) / rn
    D_en[:, 2] = np.array([vn / rn ** 2, -ve / re ** 2, -ve * tL / re ** 2])
    D_en[0, 4], D_en[1, 3], D_en[2, 3] = -1.0 / rn, 1.0 / re, tL / re
    w_in = er * w_ie + tr * w_en
    D_in = er * D_ie + tr * D_en
    F = np.zeros((15, 15))
    # position: the metric (R + h, cos L) moves with the vehicle
    F[0:3, 3:6] = np.eye(3)
    if tr:
        F[0, 0] += (vu / re - tL * vn / rn)
        F[0, 1] += ve * tL / rn
        F[0, 2] += -ve / re
        F[1, 1] += vu / rn
        F[1, 2] += -vn / rn
    # velocity
    F[3:6, 6:9] = -skew(f_n)
    F[3:6, 9:12] = -R
    if co:
        w_c = 2.0 * w_ie + w_en if tr else 2.0 * w_ie
        D_c = 2.0 * D_ie + (D_en if tr else 0.0)
        F[3:6, 0:6] += skew([ve, vn, vu]) @ D_c
        F[3:6, 3:6] += -skew(w_c)
    if "gravity" in terms:
        F[5, 2] += _FREE_AIR_MPS2_PER_M
    # attitude
    F[6:9, 6:9] = -skew(w_in)
    F[6:9, 0:6] = -D_in
    F[6:9, 12:15] = -R
    # biases
    if math.isfinite(tau_accel_s):
        F[9:12, 9:12] = -np.eye(3) / tau_accel_s
    if math.isfinite(tau_gyro_s):
        F[12:15, 12:15] = -np.eye(3) / tau_gyro_s
    return F
