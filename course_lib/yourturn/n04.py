"""Exercises of notebooks/04_newton.ipynb: one Newton step by hand, the Hessian's smallest eigenvalue."""
from __future__ import annotations

import numpy as np

from .. import optim
from .core import choice, numeric


def _g(problem, x):
    return problem.jacobian(x).T @ problem.residual(x)


def _newton_dx(problem, x):
    return np.linalg.solve(problem.hessian(x), -_g(problem, x))


numeric("04.newton_step", "Newton step dx", unit="m", rtol=1e-6,
        solve=_newton_dx,
        mistakes=lambda e, problem, x: [
            (-_g(problem, x), "that is -g, the steepest-descent direction: Newton's step also uses the curvature."),
            (-e, "the sign is wrong: the step must go downhill."),
            (np.asarray(x, dtype=float) + e, "that is the new iterate x_1 = x_0 + dx; the question asks for the step dx."),
            (np.linalg.solve(problem.jacobian(x).T @ problem.jacobian(x), -_g(problem, x)),
             "that is the Gauss-Newton step (J^T J): Newton uses the full Hessian, problem.hessian.")],
        idea=("§'Derivation': Newton minimises the second-order Taylor model at x; its step uses "
              "the full Hessian (problem.hessian) and the gradient."),
        gap=("solve (nabla^2 e) dx = __ at x, with g = J^T r."),
        example=lambda: dict(problem=optim.example_problem(), x=optim.example_problem().x0_m))


def _eigs(problem, x):
    return np.linalg.eigvalsh(problem.hessian(x))


numeric("04.hessian_min_eig", "smallest Hessian eigenvalue", unit="", rtol=1e-6,
        solve=lambda problem, x: float(_eigs(problem, x).min()),
        mistakes=lambda e, problem, x: [
            (float(np.linalg.eigvalsh(problem.jacobian(x).T @ problem.jacobian(x)).min()),
             "that is J^T J alone: the full Hessian adds sum_i r_i nabla^2 r_i, which can be negative."),
            (float(_eigs(problem, x).max()), "that is the largest eigenvalue."),
            (float(np.diag(problem.hessian(x)).min()), "that is the smallest diagonal entry, not an eigenvalue: use "
                                                       "np.linalg.eigvalsh.")],
        idea=("§'Where it fails': the full Hessian, not J^T J, decides whether Newton's model has"
              " a minimum. Which numpy routine gives the eigenvalues of a symmetric matrix?"),
        gap=("np.linalg.__(problem.hessian(x)) gives them in ascending order; take the __ one."),
        example=lambda: dict(problem=optim.example_problem(), x=np.array([20.0, 3.0])))

choice("04.quadratic", "quadratic convergence", answer="taylor",
       explanations={"step size": "Newton has no step size; the curvature sets the step.",
                     "gauss newton": "the Hessian is not J^T J (the residuals are not zero), and that would not "
                                     "explain the squaring.",
                     "quadratic cost": "the cost of ranging is not a quadratic: its Hessian changes from point to "
                                       "point."},
       idea=("Near the minimum, how good is the local model of the cost that Newton minimises at each "
             "step, and how does its error shrink from one step to the next?"),
       gap=("the model's error is O(||dx||^__): each step's error is about the square of the last"
            " one's."))
