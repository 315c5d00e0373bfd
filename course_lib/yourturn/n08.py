"""Exercises of notebooks/08_gnss_positioning.ipynb: the pseudorange likelihood, a Jacobian row, PDOP."""
from __future__ import annotations

import numpy as np

from .. import geodesy, gnss
from .core import function, numeric


def _sky():
    """A receiver in Hong Kong and six satellites 20,200 km up (a context the tests can build)."""
    rx_lla = np.array([22.3, 114.17, 10.0])
    p_rx = geodesy.lla_to_ecef(rx_lla)
    az = np.radians([10.0, 80.0, 150.0, 220.0, 290.0, 0.0])
    el = np.radians([20.0, 55.0, 35.0, 70.0, 25.0, 88.0])
    enu = np.column_stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)]) * 21_500e3
    p_sv = geodesy.enu_to_ecef(enu, rx_lla)
    return p_rx, p_sv


def _geometry(pos_rx_ecef_m, pos_sv_ecef_m):
    d = np.asarray(pos_sv_ecef_m, dtype=float) - np.asarray(pos_rx_ecef_m, dtype=float)
    return d / np.linalg.norm(d, axis=-1, keepdims=True), np.linalg.norm(d, axis=-1)


def _neg_log_likelihood(pos_rx_ecef_m, clock_bias_m, pos_sv_ecef_m, pr_m, sigma_pr_m, *, const=True, power=2,
                        half=True, sagnac=True):
    """-log p(z | x) of one epoch with the notebook's full model h_i(x) = ||p^s_i - p_r|| + Sagnac_i + b."""
    if sagnac:
        rng_m, _, _ = gnss.geometric_range(np.asarray(pos_rx_ecef_m, dtype=float), np.asarray(pos_sv_ecef_m, dtype=float))
    else:
        _, rng_m = _geometry(pos_rx_ecef_m, pos_sv_ecef_m)
    r = rng_m + clock_bias_m - np.asarray(pr_m, dtype=float)
    s = np.asarray(sigma_pr_m, dtype=float)
    return float(np.sum(r ** 2 / ((2 if half else 1) * s ** power)) + (np.sum(np.log(np.sqrt(2 * np.pi) * s)) if const else 0.0))


def _likelihood_example():
    p_rx, p_sv = _sky()
    rng = np.random.default_rng(8)
    sigma = np.array([5.0, 3.0, 3.0, 2.0, 5.0, 2.0])
    rng_m, _, _ = gnss.geometric_range(p_rx, p_sv)          # the pseudoranges carry the Sagnac term
    pr = rng_m + 1000.0 + sigma * rng.standard_normal(6)
    return dict(pos_rx_ecef_m=p_rx + np.array([3.0, -2.0, 4.0]), clock_bias_m=1001.5, pos_sv_ecef_m=p_sv,
                pr_m=pr, sigma_pr_m=sigma)


numeric("08.neg_log_likelihood", "-log p(z | x) of one epoch", unit="", rtol=1e-9, halves=True,
        solve=_neg_log_likelihood,
        mistakes=lambda e, **c: [
            (_neg_log_likelihood(**c, sagnac=False),
             "the Sagnac term is missing from h_i(x): at tens of metres it costs more than all the noise "
             "(see 'The model, term by term'); use the full model."),
            (_neg_log_likelihood(**c, const=False),
             "that is the WLS cost: the likelihood is a product of normalized densities, so its -log also carries "
             "each Gaussian's normalizing constant (which WLS may drop: it does not depend on x)."),
            (float(np.exp(-e)), "that is the likelihood p(z | x) itself (a product of densities); the question asks "
                                "for -log of it, a sum over the satellites."),
            (_neg_log_likelihood(**c, power=1), "the exponent of each Gaussian divides by sigma_i^2, not sigma_i."),
            (_neg_log_likelihood(**c, half=False), "mind the 1/2 in the exponent of each Gaussian.")],
        idea=("§'The likelihood of one epoch': p(z | x) is a product of one normalized Gaussian "
              "per satellite around the full predicted pseudorange of §'The model, term by term' "
              "(Sagnac included); -log turns the product into a sum."),
        gap=("-log p = sum_i [ (h_i(x) - rho_i)^2 / (2 sigma_i^2) + log(__) ], h_i(x) = ||p^s_i -"
             " p_r|| + Sagnac_i + b."),
        example=_likelihood_example)


def _row(pos_rx_ecef_m, pos_sv_ecef_m):
    u, _ = _geometry(pos_rx_ecef_m, pos_sv_ecef_m)
    return np.concatenate([-u, [1.0]])


def _row_cases(**_):
    p_rx, p_sv = _sky()
    return [(p_rx, p_sv[i]) for i in (0, 2, 5)] + [(geodesy.lla_to_ecef([0.0, 0.0, 0.0]),
                                                    geodesy.lla_to_ecef([0.0, 0.0, 20_200e3]))]


function("08.jacobian_row", "pseudorange_jacobian_row", reference=_row, cases=_row_cases, rtol=1e-9, atol=1e-12,
         forbidden=(gnss.pseudorange, gnss.geometric_range),
         mistakes=[(lambda p_rx, p_sv: np.concatenate([_geometry(p_rx, p_sv)[0], [1.0]]),
                    "the sign is wrong: moving towards the satellite shortens the range."),
                   (lambda p_rx, p_sv: np.concatenate([-np.asarray(p_sv) / np.linalg.norm(p_sv), [1.0]]),
                    "the line of sight runs from the receiver to the satellite, p^s - p_r, not from the Earth's centre."),
                   (lambda p_rx, p_sv: np.concatenate([-(np.asarray(p_sv) - np.asarray(p_rx)), [1.0]]),
                    "divide by the range: the position part is the unit line-of-sight vector."),
         ],

         idea=("§'Derivation: the Jacobian with sympy': differentiate the predicted pseudorange "
               "with respect to the receiver position (3 entries) and the clock bias (1 entry); "
               "leave out the tiny Sagnac part."),
         gap=("d h / d p_r = -(p^s - p_r)^T / __ ; d h / d b = __."))


def _G(pos_rx_ecef_m, pos_sv_ecef_m, clock=True):
    u, _ = _geometry(pos_rx_ecef_m, pos_sv_ecef_m)
    return np.hstack([-u, np.ones((len(u), 1))]) if clock else -u


def _pdop(pos_rx_ecef_m, pos_sv_ecef_m):
    G = _G(pos_rx_ecef_m, pos_sv_ecef_m)
    return float(np.sqrt(np.trace(np.linalg.inv(G.T @ G)[:3, :3])))


def _pdop_example():
    p_rx, p_sv = _sky()
    return dict(pos_rx_ecef_m=p_rx, pos_sv_ecef_m=p_sv)


numeric("08.pdop", "PDOP", unit="", rtol=1e-6,
        solve=_pdop,
        mistakes=lambda e, pos_rx_ecef_m, pos_sv_ecef_m: [
            (float(np.sqrt(np.trace(np.linalg.inv(_G(pos_rx_ecef_m, pos_sv_ecef_m).T @ _G(pos_rx_ecef_m, pos_sv_ecef_m))))),
             "that is GDOP: PDOP takes only the three position entries of (G^T G)^-1."),
            (e ** 2, "take the square root of the trace: DOP scales a standard deviation, sigma_pos = PDOP sigma."),
            (float(np.sqrt(np.trace(np.linalg.inv(_G(pos_rx_ecef_m, pos_sv_ecef_m, clock=False).T
                                                  @ _G(pos_rx_ecef_m, pos_sv_ecef_m, clock=False))))),
             "you left out the clock column: the clock is estimated with the position, and sharing the geometry "
             "with it makes the position worse."),
            (float(np.sqrt(np.trace((_G(pos_rx_ecef_m, pos_sv_ecef_m).T @ _G(pos_rx_ecef_m, pos_sv_ecef_m))[:3, :3]))),
             "invert G^T G first: DOP reads the covariance, not the normal matrix.")],
        idea=("§'Geometry: dilution of precision': DOP comes from the inverse of G^T G, the "
              "geometry part of the WLS covariance; PDOP uses its position block."),
        gap=("Q = (G^T G)^-1 with rows [-u_i^T, 1]; PDOP = sqrt(__ + __ + __) of Q's diagonal."),
        example=_pdop_example)
