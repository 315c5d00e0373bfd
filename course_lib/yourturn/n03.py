"""Exercises of notebooks/03_gradient_descent.ipynb: a gradient entry by hand, the stable step size."""
from __future__ import annotations

import numpy as np

from .. import optim
from .core import choice, numeric


def _g(problem, x):
    return problem.jacobian(x).T @ problem.residual(x)


def _ranges(problem, x):
    return np.linalg.norm(np.asarray(x, dtype=float) - problem.beacons_m, axis=1)


numeric("03.gradient_entry", "first gradient entry de/dx_1", unit="m", rtol=1e-6,
        solve=lambda problem, x: float(_g(problem, x)[0]),
        mistakes=lambda e, problem, x: [
            (-e, "the sign is wrong: check the residual r_i = h_i(x) - rho_i (predicted minus measured) and the "
                 "direction of x - b_i."),
            (float(_g(problem, x)[1]), "that is de/dx_2: the first entry uses the x_1 components (x_1 - b_i1)."),
            (float(problem.residual(x).sum()), "you summed the residuals alone: each one is weighted by "
                                               "how its range changes with x_1."),
            (float(problem.jacobian(x)[:, 0] @ _ranges(problem, x)),
             "you weighted by the ranges ||x - b_i||; the gradient weights by the residuals r_i = ||x - b_i|| - rho_i.")],
        idea=("§'Derivation': the gradient of the cost is J^T r. Its first entry sums each range "
              "residual times how that range changes with x_1."),
        gap=("g_1 = sum_i r_i * (x_1 - b_i1) / __, with r_i = ||x - b_i|| - __."),
        example=lambda: dict(problem=optim.example_problem(), x=np.array([0.0, 50.0])))


def _lams(problem, x):
    J = problem.jacobian(x)
    return np.linalg.eigvalsh(J.T @ J)


numeric("03.alpha_max", "largest stable step alpha_max", unit="", rtol=1e-3,
        solve=lambda problem, x: float(2.0 / _lams(problem, x).max()),
        mistakes=lambda e, problem, x: [
            (e / 2, "1 / lambda_max makes the steepest direction converge in one step; the limit is where "
                    "|1 - alpha lambda| reaches 1, further out."),
            (float(2.0 / _lams(problem, x).min()), "the limit comes from the steepest direction: lambda_max, not "
                                                   "lambda_min."),
            (float(_lams(problem, x).max() / 2), "upside down: a steeper valley (larger lambda) allows a shorter step, not a longer one."),
        ],
        idea=("§'Why the step size has a limit': near the minimum each step multiplies the error "
              "along an eigenvector of the Hessian (about J^T J) by a factor that must stay below"
              " 1 in size."),
        gap=("|1 - alpha lambda| < 1 for every eigenvalue lambda of J^T J: alpha_max = __ / "
             "lambda___."),
        example=lambda: dict(problem=optim.example_problem(), x=np.array([25.0, 45.0])))

choice("03.small_step", "gradient descent with a small step", answer="crawls",
       explanations={"diverges": "a small step never overshoots: 1 - alpha lambda stays between 0 and 1.",
                     "jumps": "a jump needs a long first step; alpha = 0.05 moves only a few metres per step.",
                     "converges": "along the flat direction of the valley 1 - alpha lambda_min is almost 1: the "
                                  "error there shrinks by a tiny factor per step, too little for 300 steps."},
       idea=("Compare the factor 1 - alpha lambda along the steep and along the flat direction of"
             " the valley."),
       gap=("along lambda_min the error shrinks by (1 - alpha lambda_min) per step: is that close"
            " to 0 or to __?"))
