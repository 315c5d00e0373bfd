"""Your turn, notebook 05 (Gauss-Newton): one step by hand, the covariance, when J^T J is exact,
and the scaled step test."""
from __future__ import annotations

import numpy as np

from .. import optim
from .core import choice, numeric


def _gn(problem, x):
    J, r = problem.jacobian(x), problem.residual(x)
    return J, r, np.linalg.solve(J.T @ J, -J.T @ r)


def _example():
    problem = optim.example_problem()
    return dict(problem=problem, x=problem.x0_m)


numeric("05.gn_step", "Gauss-Newton step dx at x0",
        solve=lambda problem, x: _gn(problem, x)[2], unit="m", rtol=1e-6,
        mistakes=lambda expected, problem, x: [
            (np.linalg.solve(problem.hessian(x), -problem.jacobian(x).T @ problem.residual(x)),
             "that is Newton's step with the full Hessian; Gauss-Newton uses J^T J."),
            (-expected, "the sign is wrong: with r = h(x) - z the step must lower the residuals."),
            (np.asarray(x, float) + expected, "that is the new iterate x_1 = x_0 + dx; the exercise asks for the "
                                              "step dx itself."),
            (-problem.jacobian(x).T @ problem.residual(x), "-J^T r is the steepest-descent direction; the "
                                                            "Gauss-Newton step also uses J^T J.")],
        idea=("§'Derivation': Gauss-Newton linearises the residual at x0 and solves the linear "
              "least-squares problem in the step; J and r come from problem.jacobian and "
              "problem.residual."),
        gap=("solve (J^T J) dx = __ with J and r at x0."),
        example=_example)


def _sigma_x1(problem, x):
    J = problem.jacobian(x)
    return np.sqrt(problem.sigma_m ** 2 * np.linalg.inv(J.T @ J)[0, 0])


def _estimate():
    problem = optim.example_problem()
    return dict(problem=problem, x=optim.gauss_newton(problem.residual, problem.jacobian, problem.x0_m).x)


numeric("05.sigma_x1", "1-sigma of x_1 at the estimate",
        solve=_sigma_x1, unit="m", rtol=1e-4,
        mistakes=lambda expected, problem, x: [
            (expected ** 2, "that is the variance in m^2; take the square root."),
            (np.sqrt(problem.sigma_m ** 2 / (problem.jacobian(x).T @ problem.jacobian(x))[0, 0]),
             "that inverts only one entry of J^T J: invert the whole matrix, then read its entry "
             "(x_1 and x_2 are correlated)."),
            (expected / problem.sigma_m, "the range noise is missing: these residuals are not "
                                         "whitened, so the covariance carries the noise variance.")],
        idea=("§'Covariance of the estimate': at the estimate the covariance is the inverse of "
              "the normal matrix, scaled by the noise of these (unwhitened) ranges."),
        gap=("Sigma_x = __ (J^T J)^-1 at the estimate; sigma of x_1 = sqrt of entry (__, __)."),
        example=_estimate)


choice("05.exact_when", "when J^T J is Newton's Hessian exactly", answer="zero or linear residuals",
       accept=("linear or zero residuals", "linear residuals", "zero residuals", "linear", "zero", "affine residuals",
               "residuals zero or linear", "residuals linear or zero", "linear model"),
       explanations={"small step": "the dropped term sum_i r_i nabla^2 r_i does not depend on the step.",
                     "square J": "the shape of J does not matter; the residuals and their curvature do.",
                     "good start": "a good start makes Gauss-Newton converge, but the dropped term is still there."},
       idea=("Compare Newton's Hessian, J^T J plus a sum of residual-weighted curvatures, with "
             "J^T J: when is that sum zero?"),
       gap=("the dropped term is sum_i r_i nabla^2 r_i: it vanishes when every r_i is __ or every"
            " nabla^2 r_i is __."))


def _scaled_step(residual, jacobian, x):
    J, r = jacobian(x), residual(x)
    dx = np.linalg.lstsq(J, -r, rcond=None)[0]
    D = np.linalg.norm(J, axis=0)
    return np.linalg.norm(D * dx) / np.linalg.norm(D * x)


def _two_scales():
    """The example problem with x_2 in km: two unknowns of very different size, as in Misra1a."""
    problem = optim.example_problem()
    s = np.array([1.0, 1000.0])
    return dict(residual=lambda y: problem.residual(s * y), jacobian=lambda y: problem.jacobian(s * y) * s,
                x=np.array([25.0, 0.044]))


def _step_mistakes(expected, residual, jacobian, x):
    J, r = jacobian(x), residual(x)
    dx = np.linalg.lstsq(J, -r, rcond=None)[0]
    D2 = np.einsum("ij,ij->j", J, J)
    return [(np.linalg.norm(dx) / np.linalg.norm(x),
             "that is the unscaled step: a small unknown's step vanishes beside a large one's. Weigh each "
             "component by the size of its column of J."),
            (np.linalg.norm(D2 * dx) / np.linalg.norm(D2 * x),
             "D holds the column norms ||J_j||, not their squares diag(J^T J)."),
            (np.linalg.norm(np.linalg.norm(J, axis=0) * dx),
             "the test is relative to the size of x, scaled the same way.")]


numeric("05.scaled_step", "relative scaled Gauss-Newton step",
        solve=_scaled_step, rtol=1e-6, mistakes=_step_mistakes,
        idea=("§'When to stop': the step test weighs each unknown by its column of J, so that an "
              "unknown of small size is not ignored beside a large one; the test is relative to "
              "the size of x."),
        gap=("dx = Gauss-Newton step at x; D = diag of the column __ of J; the test is ||D dx|| /"
             " ||__||."),
        example=_two_scales)
