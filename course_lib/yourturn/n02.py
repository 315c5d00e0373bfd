"""Exercises of notebooks/02_linear_least_squares.ipynb: weights, the covariance of the estimate, WLS."""
from __future__ import annotations

import numpy as np

from .. import lsq
from .core import function, numeric


def _wmean(z_m, w):
    z, w = np.asarray(z_m, dtype=float), np.asarray(w, dtype=float)
    return float(np.sum(w * z) / np.sum(w))


numeric("02.weighted_mean", "weighted least-squares estimate of one quantity", unit="m", rtol=1e-6,
        solve=lambda z_m, sigma_m: _wmean(z_m, 1.0 / np.asarray(sigma_m, dtype=float) ** 2),
        mistakes=lambda e, z_m, sigma_m: [
            (float(np.mean(z_m)), "that is the unweighted mean: weight each measurement by 1/sigma^2."),
            (_wmean(z_m, 1.0 / np.asarray(sigma_m, dtype=float)), "weights are inverse variances 1/sigma^2, not 1/sigma."),
            (_wmean(z_m, np.asarray(sigma_m, dtype=float) ** 2), "the weights are upside down: a noisier measurement "
                                                                 "must count less, w = 1/sigma^2.")],
        idea=("One unknown measured several times: the normal equations of §2 with H a column of "
              "ones. Each measurement counts by its weight, the inverse of its variance."),
        gap=("x = sum(w_i z_i) / __, with w_i = 1 / __."),
        example=lambda: dict(z_m=(1.0, 2.0, 6.0), sigma_m=(1.0, 1.0, 2.0)))


def _line_H(t_s):
    t = np.asarray(t_s, dtype=float)
    return np.column_stack([np.ones_like(t), t])


def _normal_matrix(t_s, w):
    H = _line_H(t_s)
    return H.T @ (np.asarray(w, dtype=float)[:, None] * H)


def _sigma_p0(t_s, sigma_m):
    return float(np.sqrt(np.linalg.inv(_normal_matrix(t_s, 1.0 / np.asarray(sigma_m, dtype=float) ** 2))[0, 0]))


numeric("02.sigma_p0", "1-sigma of the fitted p0", unit="m", rtol=1e-4,
        solve=_sigma_p0,
        mistakes=lambda e, t_s, sigma_m: [
            (e ** 2, "that is the variance [Sigma_x]_00 (m^2): take its square root."),
            (float(np.sqrt(1.0 / _normal_matrix(t_s, 1.0 / np.asarray(sigma_m, dtype=float) ** 2)[0, 0])),
             "you inverted one diagonal entry of the normal matrix: invert the whole matrix first, then read its entry; "
             "the speed is estimated together with p0 and shares its uncertainty."),
            (float(np.sqrt(np.linalg.inv(_normal_matrix(t_s, 1.0 / np.asarray(sigma_m, dtype=float)))[0, 0])),
             "the weights are 1/sigma^2, not 1/sigma."),
            (float(np.sqrt(np.linalg.inv(_normal_matrix(t_s, np.ones(len(t_s))))[0, 0])),
             "you left out the weights: the last two points are noisier and must count less.")],
        idea=("§5: the covariance of the estimate comes from the weighted normal matrix of the "
              "line fit (rows [1, t_i]); p0 is estimated together with the speed."),
        gap=("Sigma_x = (H^T __ H)^-1 ; sigma of p0 = sqrt of its (__, __) entry."),
        example=lambda: dict(t_s=(0.0, 1.0, 2.0, 3.0, 4.0), sigma_m=(1.0, 1.0, 1.0, 2.0, 2.0)))


def _wls_reference(H, z, sigma):
    return lsq.solve(H, z, Sigma=np.asarray(sigma, dtype=float) ** 2).x


def _wls_cases(**_):
    rng = np.random.default_rng(1)
    out = []
    for m, n in [(5, 2), (8, 3), (12, 4)]:
        out.append((rng.normal(size=(m, n)), 10.0 * rng.normal(size=m), np.geomspace(0.1, 10.0, m)[rng.permutation(m)]))
    return out


def _wls_with(weight):
    def wls(H, z, sigma):
        W = np.diag(weight(np.asarray(sigma, dtype=float)))
        return np.linalg.solve(H.T @ W @ H, H.T @ W @ z)
    return wls


function("02.my_wls", "my_wls", reference=_wls_reference, cases=_wls_cases, rtol=1e-8,
         forbidden=(lsq.solve, lsq.normal_equations),
         mistakes=[(lambda H, z, sigma: np.linalg.lstsq(H, z, rcond=None)[0],
                    "that is ordinary least squares: the weights 1/sigma^2 are missing."),
                   (_wls_with(lambda s: 1.0 / s), "weights are 1/sigma^2, not 1/sigma."),
                   (_wls_with(lambda s: s ** 2), "you weighted by the variances themselves: a noisier row must count less, not more.")],
         idea=("§3 writes weighted least squares in ten lines: weight each row by its "
               "measurement's certainty, then solve the normal equations (or whiten and use an "
               "ordinary solver)."),
         gap=("solve (H^T W H) x = H^T W z with W = diag(__), or divide each row of H and z by __"
              " and call np.linalg.lstsq."))
