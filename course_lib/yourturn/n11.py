"""Exercises of notebooks/11_ins_and_gnss_ins.ipynb."""
from __future__ import annotations

import math

from .core import numeric

EARTH_RATE_RADPS = 7.292115e-5


def _theta_dot(att_rpy_rad, omega_body_radps):
    phi = att_rpy_rad[0]
    return math.cos(phi) * omega_body_radps[1] - math.sin(phi) * omega_body_radps[2]


numeric("11.pitch_rate", "pitch rate theta_dot from the body rate (ZYX Euler angles)",
        solve=lambda att_rpy_rad, omega_body_radps: _theta_dot(att_rpy_rad, omega_body_radps), unit="rad/s",
        rtol=1e-6, atol=1e-12,
        mistakes=lambda e, att_rpy_rad, omega_body_radps: [
            (omega_body_radps[1], "with roll, the body y rate is not the pitch rate: roll turns y and z together"),
            (math.cos(att_rpy_rad[0]) * omega_body_radps[1] + math.sin(att_rpy_rad[0]) * omega_body_radps[2],
             "the sign of the w_z term is wrong: check the second row of the slide's Euler-rate matrix"),
            (math.sin(att_rpy_rad[2]) * omega_body_radps[0] + math.cos(att_rpy_rad[2]) * omega_body_radps[1],
             "that is the rate of the reversed product R_X R_Y R_Z; the kit's attitude is R_z R_y R_x"),
            ((math.sin(att_rpy_rad[0]) * omega_body_radps[1] + math.cos(att_rpy_rad[0]) * omega_body_radps[2])
             / math.cos(att_rpy_rad[1]), "that is the yaw rate (third row)")],
        idea=("§1: the Euler-angle rates follow from the body rate through the slide's Euler-rate"
              " matrix for ZYX angles; with roll, the body y and z rates both feed the pitch "
              "rate."),
        gap=("theta_dot = cos(phi) w_y __ sin(phi) w_z (the second row of the matrix)."),
        example=lambda: dict(att_rpy_rad=(0.3, -0.2, 1.0), omega_body_radps=(0.01, 0.05, -0.2)))


numeric("11.outage_drift", "position error after t seconds from a velocity error and an accelerometer bias",
        solve=lambda dv_mps, b_mps2, t_s: dv_mps * t_s + b_mps2 * t_s ** 2 / 2, unit="m", rtol=1e-3, halves=True,
        mistakes=lambda e, dv_mps, b_mps2, t_s: [
            (b_mps2 * t_s ** 2 / 2, "that is the bias alone: the velocity error adds its own drift"),
            (dv_mps * t_s, "that is the velocity error alone: the accelerometer bias adds its own drift"),
            (dv_mps * t_s + b_mps2 * t_s ** 2, "the bias term: the double integral of a constant is not b t^2")],
        idea=("During an outage the errors of notebook 10 integrate: a velocity error once, an "
              "accelerometer bias twice; their effects add."),
        gap=("p_err = dv t + b t^__ / __."),
        example=lambda: dict(dv_mps=0.2, b_mps2=0.01, t_s=10.0))


def _coriolis_h(lat_deg, speed_mps):
    return 2 * EARTH_RATE_RADPS * math.sin(math.radians(lat_deg)) * speed_mps


numeric("11.coriolis", "horizontal Coriolis acceleration of a car driving at constant speed",
        solve=lambda lat_deg, speed_mps: _coriolis_h(lat_deg, speed_mps), unit="m/s^2", rtol=1e-3,
        mistakes=lambda e, lat_deg, speed_mps: [
            (2 * EARTH_RATE_RADPS * speed_mps, "that is the size of the whole vector; only one component of the "
                                               "Earth rate turns a horizontal velocity horizontally"),
            (EARTH_RATE_RADPS * math.sin(math.radians(lat_deg)) * speed_mps, "a factor 2 is missing from the Coriolis term"),
            (2 * EARTH_RATE_RADPS * math.cos(math.radians(lat_deg)) * speed_mps,
             "cos(lat) is the North (horizontal) Earth-rate component; its cross product with v points up"),
            (2 * EARTH_RATE_RADPS * math.sin(lat_deg) * speed_mps, "the latitude is in degrees: convert before sin")],
        idea=("§3: Coriolis comes from the Earth's rate crossed with the velocity; for a "
              "horizontal velocity only one component of the Earth rate turns it horizontally."),
        gap=("a = 2 Omega_ie x v; horizontally |a| = 2 Omega __(lat) v."),
        example=lambda: dict(lat_deg=22.3, speed_mps=12.4))
