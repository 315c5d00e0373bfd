"""Exercises of notebooks/07_robust_estimation.ipynb: one IRLS weight, the Huber weight, a convex kernel."""
from __future__ import annotations

import numpy as np

from .. import robust
from .core import choice, function, numeric


def _u(z_m, h_row, x, sigma_m):
    return (float(np.dot(h_row, x)) - z_m) / sigma_m


numeric("07.irls_weight", "IRLS weight of one measurement", unit="", rtol=1e-6,
        solve=lambda z_m, h_row, x, sigma_m, k: float(robust.Huber(k).weight(_u(z_m, h_row, x, sigma_m))),
        mistakes=lambda e, z_m, h_row, x, sigma_m, k: [
            (float(robust.Huber(k).weight(_u(z_m, h_row, x, sigma_m) * sigma_m)),
             "the kernel acts on the normalized residual u, not on r in metres: normalize by the measurement's sigma first."),
            (1.0, "w = 1 only inside the kernel width, |u| <= k; this residual lies outside."),
            (float(robust.Huber(k).psi(_u(z_m, h_row, x, sigma_m))),
             "that is the influence psi(u), not the IRLS weight (§3 relates the two)."),
            (float(robust.Huber(k).weight(_u(z_m, h_row, x, sigma_m))) ** 2,
             "you squared the weight: it multiplies each row's information once.")],
        idea=("§3: IRLS gives each measurement a weight from its normalized residual u (residual "
              "over sigma) through the kernel's weight function; Huber's is flat inside the width"
              " k and falls outside."),
        gap=("u = (h^T x - z) / __; Huber w(u) = 1 if |u| <= k, else __ / |u|."),
        example=lambda: dict(z_m=12.0, h_row=np.array([1.0, 2.0]), x=np.array([2.0, 3.0]), sigma_m=0.5, k=1.345))


def _huber_cases(**_):
    return [(np.array([-3.0, -4.0, -10.0]), 1.5), (np.array([3.0, 0.2, 1.345]), 1.345),
            (np.array([-10.0, 0.0, 2.0]), 2.0), (5.0, 1.0)]


function("07.huber_weight", "huber_weight",
         reference=lambda u, k: robust.Huber(k).weight(np.asarray(u, dtype=float)),
         cases=_huber_cases, rtol=1e-9, atol=1e-12, forbidden=(robust.Huber.weight, robust.Huber.psi),
         mistakes=[(lambda u, k: np.ones_like(np.asarray(u, dtype=float)), "that is the L2 weight, 1 everywhere."),
                   (lambda u, k: np.where(np.asarray(u) <= k, 1.0, k / np.where(np.asarray(u) == 0, 1.0, np.asarray(u, dtype=float))),
                    "negative residuals: compare |u| with k, and divide by |u|."),
                   (lambda u, k: np.clip(np.asarray(u, dtype=float), -k, k),
                    "that is psi(u), the influence, not the weight (§3 relates the two).")],
         idea=("§2-3: Huber's weight is 1 inside the width k and falls like 1/|u| outside; it "
               "must work on arrays (np.where) and on negative u."),
         gap=("w(u) = 1 where |u| <= k, else __ / |u| (mind u = 0)."))

choice("07.convex_kernel", "convex kernel", answer="Huber", accept=("L1", "L2"),
       explanations={"cauchy": "Cauchy's influence redescends: its cost is not convex and can have several minima.",
                     "geman mcclure": "Geman-McClure redescends even faster than Cauchy: non-convex.",
                     "gemanmcclure": "Geman-McClure redescends even faster than Cauchy: non-convex.",
                     "tukey": "Tukey's biweight redescends to zero influence: non-convex."},
       idea=("§2: a kernel gives a convex cost when its influence psi(u) never decreases."),
       gap=("plot psi(u) of each kernel of §2 (robust.get(name).psi): a redescending psi, one that falls "
            "back towards __ for large |u|, makes the cost non-convex."))
