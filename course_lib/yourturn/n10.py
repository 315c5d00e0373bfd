"""Exercises of notebooks/10_imu_errors_and_calibration.ipynb."""
from __future__ import annotations

import numpy as np

from .core import numeric

G = 9.80665


numeric("10.accel_drift", "position error after t seconds of a constant accelerometer bias",
        solve=lambda b_mps2, t_s: b_mps2 * t_s ** 2 / 2, unit="m", rtol=1e-3, halves=True,
        mistakes=lambda e, b_mps2, t_s: [
            (b_mps2 * t_s, "that is the velocity error b t (m/s); integrate once more"),
            (b_mps2 * t_s ** 2, "the double integral of a constant is not b t^2: a factor is missing"),
            (G * b_mps2 * t_s ** 3 / 6, "g b t^3 / 6 is the law of a gyro bias (tilt), not of an accelerometer bias")],
        idea=("§2: a constant accelerometer error, integrated twice from rest, becomes a position"
              " error that grows with time."),
        gap=("p_err = b t^__ / __."),
        example=lambda: dict(b_mps2=0.02, t_s=30.0))


def _updown(up_mps2, down_mps2, g_mps2):
    return np.array([up_mps2, down_mps2, g_mps2], dtype=float)


numeric("10.updown_bias", "accelerometer bias from the up and down readings",
        solve=lambda up_mps2, down_mps2, g_mps2: (up_mps2 + down_mps2) / 2, unit="m/s^2", rtol=1e-6, atol=1e-9,
        halves=True,
        mistakes=lambda e, up_mps2, down_mps2, g_mps2: [
            ((up_mps2 - down_mps2) / 2, "(up - down) / 2 is the sensed g times the scale, not the bias: the down "
                                        "reading is already negative"),
            (up_mps2 + down_mps2, "the sum holds the bias more than once"),
            ((up_mps2 + down_mps2) / (2 * g_mps2), "the bias is in m/s^2: do not divide by g"),
            (up_mps2 - g_mps2, "the up reading alone mixes bias and scale error; use both readings")],
        idea=("§3: with the axis up and then down, the scale factor multiplies g with opposite "
              "signs; the bias does not change sign."),
        gap=("up = s g + b, down = -s g + b: combine them so that g drops out; bias = (__) / 2."),
        example=lambda: dict(up_mps2=9.83, down_mps2=-9.79, g_mps2=9.80))


numeric("10.scale_error", "scale-factor error s (deviation from 1) from the up and down readings",
        solve=lambda up_mps2, down_mps2, g_mps2: (up_mps2 - down_mps2) / (2 * g_mps2) - 1, unit="", rtol=1e-4,
        atol=1e-9,
        mistakes=lambda e, up_mps2, down_mps2, g_mps2: [
            ((up_mps2 - down_mps2) / (2 * g_mps2), "that is the whole diagonal entry 1 + s (the slide's s_xx); the kit's "
                                                    "scale-factor error is its deviation from 1"),
            ((up_mps2 - down_mps2) / g_mps2 - 1, "up - down holds g more than once"),
            ((up_mps2 + down_mps2) / (2 * g_mps2), "(up + down) / 2 is the bias; the scale comes from the difference"),
            (((up_mps2 - down_mps2) / (2 * g_mps2) - 1) * 1e6, "give s as a plain number, not in ppm")],
        idea=("§3: the difference of the up and down readings removes the bias and leaves the "
              "scale factor times g twice; the kit's s is the deviation from 1."),
        gap=("up - down = 2 (1 + s) g: s = __ - 1."),
        example=lambda: dict(up_mps2=9.83, down_mps2=-9.79, g_mps2=9.80))


def _arw(taus_s, adev):
    return float(np.exp(np.interp(0.0, np.log(taus_s), np.log(adev))))


numeric("10.allan_arw", "angle random walk N read off the Allan deviation",
        solve=lambda taus_s, adev, rate_hz: _arw(taus_s, adev), unit="rad/s/sqrt(Hz)", rtol=0.05,
        mistakes=lambda e, taus_s, adev, rate_hz: [
            (float(np.min(adev)), "the minimum of the curve is the bias instability; N is the -1/2 line at tau = 1 s"),
            (float(adev[0]), "that is sigma at the shortest tau (one sample: N sqrt(rate)); read the line at tau = 1 s"),
            (e * 180 / np.pi, "keep the unit of the curve (rad/s), not degrees"),
            (e * 180 / np.pi * 3600, "that reading is in deg/h, the unit of the plot's axis: the answer is asked in "
                                     "rad/s/sqrt(Hz), the unit of the curve before the plot converts it"),
            (e * 180 / np.pi * 60, "that is N in deg/sqrt(h), the datasheet unit: give it in rad/s/sqrt(Hz)"),
            (e ** 2, "that is the Allan variance at 1 s; N is read off the deviation (its square root)")],
        idea=("§1.1: on the slope -1/2 part of the gyro curve the white noise dominates; N is "
              "read at one particular tau, in the unit of the curve before the plot's conversion "
              "(rad/s)."),
        gap=("sigma(tau) = N / sqrt(tau) on that line: read sigma at tau = __ s (interpolate in "
             "log-log)."),
        example=lambda: dict(taus_s=np.logspace(-2, 3, 51), adev=1e-3 / np.sqrt(np.logspace(-2, 3, 51)) + 1e-5,
                             rate_hz=100.0))
