"""Exercises of notebooks/09_kalman_filter.ipynb: the Kalman gain, Q of the constant-velocity model, one update."""
from __future__ import annotations

import numpy as np

from .. import kalman
from .core import function, numeric


def _arrays(P_prior, H, R):
    return (np.atleast_2d(np.asarray(P_prior, dtype=float)), np.atleast_2d(np.asarray(H, dtype=float)),
            np.atleast_2d(np.asarray(R, dtype=float)))


def _gain(P_prior, H, R):
    P, H, R = _arrays(P_prior, H, R)
    S = H @ P @ H.T + R
    return P @ H.T @ np.linalg.inv(S)


def _gain_mistakes(e, P_prior, H, R):
    P, H, R = _arrays(P_prior, H, R)
    S = H @ P @ H.T + R
    return [(P @ H.T @ np.linalg.inv(R), "you divided by R alone: the gain divides by the innovation covariance, which also holds the prediction's uncertainty."),
            (P @ H.T @ S, "you multiplied by the innovation covariance: it must be inverted."),
            (H.T @ np.linalg.inv(S), "the prior covariance P^- is missing from the gain."),
            (R @ np.linalg.inv(S) if R.shape == P.shape else (np.eye(len(P)) - P @ H.T @ np.linalg.inv(S) @ H)[:, :1],
             "that weights the prediction, not the measurement.")]


numeric("09.kf_gain", "Kalman gain K", unit="", rtol=1e-6,
        solve=_gain, mistakes=_gain_mistakes,
        idea=("§1-2: the gain weighs the prediction's covariance against the innovation's "
              "covariance; its shape is state size x measurement size."),
        gap=("S = H P^- H^T + __, then K = P^- H^T __ (shape n x m)."),
        example=lambda: dict(P_prior=np.array([[4.0, 1.0], [1.0, 2.0]]), H=np.array([[1.0, 0.0]]),
                             R=np.array([[12.0]])))

numeric("09.q_pp", "position variance Q_pp of one prediction", unit="m^2", rtol=1e-6,
        solve=lambda q, dt_s: float(kalman.white_acceleration_q(dt_s, q)[0, 0]), halves=True,
        mistakes=lambda e, q, dt_s: [
            (q * dt_s ** 2 / 2, "that is the position-velocity covariance Q_pv; Q_pp integrates one power of tau more."),
            (q * dt_s, "q dt is the velocity variance Q_vv; the position integrates the velocity once more."),
            (q * dt_s ** 3, "the integral of tau^2 from 0 to dt is not dt^3: a factor is missing."),
            (q * dt_s ** 2, "the power of dt is too low: the position integrates the acceleration twice.")],
        idea=("§3: Q integrates the white acceleration's effect over one step: the velocity "
              "integrates it once, the position twice."),
        gap=("Q_pp = q * int_0^dt tau^__ dtau."),
        example=lambda: dict(q=0.5, dt_s=4.0))


def _update_1d(x_prior, P_prior, z, R):
    f = kalman.KalmanFilter([x_prior], [[P_prior]], H=[[1.0]], R=[[R]])
    f.update([z])
    return np.array([f.x[0], f.P[0, 0]])


def _update_cases(**_):
    return [(0.0, 4.0, 2.0, 12.0), (10.0, 1.0, 12.0, 1.0), (-3.0, 100.0, 5.0, 0.01), (1.0, 0.01, 50.0, 25.0)]


function("09.kf_update_1d", "kf_update_1d", reference=_update_1d, cases=_update_cases, rtol=1e-9, atol=1e-12,
         forbidden=(kalman.KalmanFilter.update, kalman.KalmanFilter.update_innovation),
         mistakes=[(lambda x, P, z, R: (x + P / R * (z - x), (1 - P / R) * P),
                    "K divides by the innovation variance, which also holds P^-, not by R alone."),
                   (lambda x, P, z, R: (x + P / (P + R) * (z - x), P - P / (P + R)),
                    "the variance update: K multiplies P^-, it is not subtracted from it."),
                   (lambda x, P, z, R: (x + P / (P + R) * (x - z), (1 - P / (P + R)) * P),
                    "the innovation is z - x^- (measured minus predicted): the update moves towards z."),
                   (lambda x, P, z, R: (x + P / (P + R) * (z - x), P),
                    "the update also shrinks the variance.")],
         idea=("§2 writes the 1-D filter in ten lines: a gain from the two variances, a "
               "correction along the innovation, a smaller variance after the update."),
         gap=("K = P^- / (P^- + __); x^+ = x^- + K (__ - x^-); P^+ = (1 - __) P^-; return "
              "(x_post, P_post)."))
