"""Exercises of notebooks/01_map_estimation.ipynb: fuse a prior and a fix, MLE against MAP."""
from __future__ import annotations

import numpy as np

from .core import choice, numeric


def _info(*sigmas):
    return sum(1.0 / np.asarray(s, dtype=float) ** 2 for s in sigmas)


numeric("01.posterior_sigma", "posterior sigma (prior + one fix)", unit="m", rtol=1e-3,
        solve=lambda sigma_prior_m, sigma_meas_m: 1.0 / np.sqrt(_info(sigma_prior_m, sigma_meas_m)),
        mistakes=lambda e, sigma_prior_m, sigma_meas_m: [
            (e ** 2, "that is the posterior variance (m^2): take its square root."),
            (sigma_prior_m * sigma_meas_m / (sigma_prior_m + sigma_meas_m),
             "you added 1/sigma; what adds are the informations 1/sigma^2."),
            (np.hypot(sigma_prior_m, sigma_meas_m), "you added the variances, as for the sum of two errors; fusing "
                                                    "two sources adds their informations 1/sigma^2."),
            (lambda a: a > min(sigma_prior_m, sigma_meas_m),
             "the posterior is never less certain than the better of the two sources.")],
        idea=("Fusing a prior and one fix: in §4 the informations (inverse variances) of the two "
              "sources combine. Which is the posterior's sigma, its information or the root of "
              "something?"),
        gap=("1/sigma_post^2 = 1/sigma_p^2 + __ ; then sigma_post = __ (a square root)."),
        example=lambda: dict(sigma_prior_m=3.0, sigma_meas_m=4.0))


def _map_1d(x_prior_m, sigma_prior_m, z_m, sigma_meas_m):
    wp, wz = _info(sigma_prior_m), _info(sigma_meas_m)
    return (wp * x_prior_m + wz * z_m) / (wp + wz)


numeric("01.map_estimate", "MAP estimate (prior + one fix)", unit="m", rtol=1e-4,
        solve=_map_1d,
        mistakes=lambda e, x_prior_m, sigma_prior_m, z_m, sigma_meas_m: [
            ((x_prior_m + z_m) / 2, "the plain average ignores how certain each source is: weight by 1/sigma^2."),
            (_map_1d(x_prior_m, sigma_meas_m, z_m, sigma_prior_m),
             "the weights are swapped: the more certain source must pull harder."),
            ((x_prior_m / sigma_prior_m + z_m / sigma_meas_m) / (1 / sigma_prior_m + 1 / sigma_meas_m),
             "weights are the inverse variances 1/sigma^2, not 1/sigma.")],
        idea=("§4 derives the MAP estimate in one dimension: the cost has one quadratic term per "
              "source, each weighted by how certain that source is. Set its derivative to zero."),
        gap=("x_MAP = (w_p x_prior + w_z z) / (__ + __) with weights w = __ (in terms of sigma)."),
        example=lambda: dict(x_prior_m=0.0, sigma_prior_m=3.0, z_m=10.0, sigma_meas_m=4.0))


def _mle(z_m, sigma_meas_m, x_prior_m, sigma_prior_m):
    return float(np.mean(np.asarray(z_m, dtype=float)))


numeric("01.mle", "maximum-likelihood estimate of the fixes", unit="m", rtol=1e-6,
        solve=_mle,
        mistakes=lambda e, z_m, sigma_meas_m, x_prior_m, sigma_prior_m: [
            (float(np.sum(_info(np.full(len(z_m), sigma_meas_m)) * np.asarray(z_m)) + _info(sigma_prior_m) * x_prior_m)
             / (float(np.sum(_info(np.full(len(z_m), sigma_meas_m)))) + float(_info(sigma_prior_m))),
             "that is the MAP estimate: the MLE maximises the likelihood p(z | x) alone, without the prior p(x)."),
            (x_prior_m, "that is the prior's mean: the MLE does not use the prior at all."),
            (float(np.mean([x_prior_m, *z_m])), "you counted the prior as one more fix: the MLE has no prior."),
            (float(np.median(z_m)), "the median is the MLE for Laplace noise; with Gaussian noise of equal sigma the "
                                    "likelihood peaks elsewhere.")],
        idea=("§7: the MLE maximises the likelihood p(z | x) of the fixes alone. What does the "
              "prior contribute to it?"),
        gap=("minimise sum_i (z_i - x)^2 / (2 sigma^2): with equal sigmas the minimiser is the __"
             " of the z_i."),
        example=lambda: dict(z_m=(104.2, 101.1, 105.9), sigma_meas_m=3.0, x_prior_m=100.0, sigma_prior_m=4.0))

choice("01.factor_kind", "factor of a motion model", answer="propagation",
       accept=("prediction", "transition"),
       explanations={"update": "update factors p(z_k | x_k) come from measurements of the current state, such as "
                               "GNSS; a motion model links x_k to x_(k-1).",
                     "likelihood": "the likelihood p(z_k | x_k) is the update factor; a motion model links two states.",
                     "prior": "the prior p(x_0) is used once, at the start; a motion model links every x_k to x_(k-1)."},
       idea=("§2 names the two kinds of factor of the recursion: one comes from a measurement, "
             "the other links two consecutive states."),
       gap=("p(x_k | x_(k-1), u_k) is the __ factor; p(z_k | x_k) is the update factor."))
