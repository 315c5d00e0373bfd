"""Your turn, notebook 06 (Levenberg-Marquardt): one damped step, the gradient-descent limit, the
gain ratio of the default update, and what a failed trial does."""
from __future__ import annotations

import numpy as np

from .. import optim
from .core import choice, numeric


def _example():
    problem = optim.example_problem()
    return dict(problem=problem, x=problem.x0_m, mu=10.0)


def _lm(problem, x, mu, d=None):
    J, r = problem.jacobian(x), problem.residual(x)
    D = np.eye(J.shape[1]) if d is None else np.diag(d)
    return np.linalg.solve(J.T @ J + mu * D, -J.T @ r)


def _lm_mistakes(expected, problem, x, mu):
    J, r = problem.jacobian(x), problem.residual(x)
    g = J.T @ r
    return [(-expected, "the sign is wrong: the damped step must still go downhill."),
            (np.linalg.solve(J.T @ J, -g), "that is the Gauss-Newton step (mu = 0)."),
            (-g / mu, "that is the large-mu limit; at this mu J^T J still matters."),
            (_lm(problem, x, mu, np.diag(J.T @ J)), "that is Marquardt's scaling D = diag(J^T J); this exercise "
                                                    "damps with D = I."),
            (np.asarray(x, float) + expected, "that is the trial point x + dx; the exercise asks for the step dx.")]


numeric("06.lm_step", "LM step at x0 with D = I",
        solve=_lm, unit="m", rtol=1e-6, mistakes=_lm_mistakes,
        idea=("§'Derivation': LM adds a damping term mu D to Gauss-Newton's normal matrix; here D"
              " is the identity."),
        gap=("solve (J^T J + __) dx = -J^T r at x0."),
        example=_example)

numeric("06.alpha", "equivalent gradient-descent step size alpha",
        solve=lambda mu: 1.0 / mu, rtol=1e-6,
        mistakes=lambda expected, mu: [
            (mu, "you gave mu itself: mu multiplies dx in the damped equation, alpha multiplies g in dx = -alpha g."),
            (1.0 / mu ** 2, "one power of mu too many: mu appears once in the damped equation."),
            (-1.0 / mu, "alpha is a positive step length; the minus sign is in dx = -alpha g.")],
        idea=("§'mu large': when mu dwarfs the entries of J^T J, the LM equation loses J^T J. "
              "Compare what is left with a gradient-descent step, dx along -g scaled by alpha."),
        gap=("for large mu, (J^T J + mu I) dx = -g becomes __ dx ~ -g; read alpha off dx = -alpha"
             " g."),
        example=lambda: dict(mu=1e4))


def _gain(problem, x, mu):
    J, r = problem.jacobian(x), problem.residual(x)
    g = J.T @ r
    dx = np.linalg.solve(J.T @ J + mu * np.eye(J.shape[1]), -g)
    actual = problem.cost(x) - problem.cost(np.asarray(x, float) + dx)
    predicted = 0.5 * dx @ (mu * dx - g)
    return actual, predicted


numeric("06.gain_ratio", "gain ratio rho = actual / predicted decrease", halves=True,
        solve=lambda problem, x, mu: _gain(problem, x, mu)[0] / _gain(problem, x, mu)[1], rtol=1e-6,
        mistakes=lambda expected, problem, x, mu: [
            (1.0 / expected, "upside down: the ratio is the other way round."),
            (-expected, "the sign: the actual decrease is e(x) - e(x + dx), positive when the cost drops."),
            (_gain(problem, x, mu)[0] / (0.5 * float(np.sum(np.square(problem.jacobian(x) @ _lm(problem, x, mu))))),
             "1/2 ||J dx||^2 is not the decrease the damped model predicts: it leaves out the damping term and "
             "the gradient.")],
        idea=("§'Derivation': the gain ratio compares the decrease the cost really had with the "
              "decrease the damped linear model predicted for the same step."),
        gap=("rho = [e(x) - e(x + dx)] / [L(0) - L(dx)], with L(0) - L(dx) = 1/2 dx^T (__ dx - "
             "g)."),
        example=lambda: dict(problem=optim.example_problem(), x=np.array([60.0, 0.0]), mu=1.0))

choice("06.after_failure", "what LM does after a trial step raised the cost", answer="reject and increase mu",
       explanations={"accept and decrease mu": "that would be Gauss-Newton's blind trust; LM keeps only steps "
                                               "that lower the cost.",
                     "accept and increase mu": "a step that raises the cost is never kept.",
                     "keep mu and retry": "the same mu gives the same step again: nothing would change."},
       idea=("A larger mu gives a shorter, more gradient-like step. What should happen to a step "
             "that made things worse, and to mu?"),
       gap=("a trial that raises the cost is __; the next trial uses a __ mu."))
