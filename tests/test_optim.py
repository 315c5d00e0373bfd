"""course_lib.optim against scipy.optimize.least_squares, plus the properties the lecture states."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import least_squares

from course_lib import optim

SOLVERS = [optim.gauss_newton, optim.levenberg_marquardt, optim.newton]


def exp_problem(seed: int, m: int = 40):
    """y = a exp(-b t) + c + noise: a small, well-posed nonlinear least-squares problem."""
    rng = np.random.default_rng(seed)
    a, b, c = rng.uniform(1, 3), rng.uniform(0.5, 2), rng.uniform(-1, 1)
    t = np.linspace(0, 4, m)
    y = a * np.exp(-b * t) + c + rng.normal(0, 0.02, m)

    def residual(x):
        return x[0] * np.exp(-x[1] * t) + x[2] - y

    def jacobian(x):
        e = np.exp(-x[1] * t)
        return np.stack([e, -x[0] * t * e, np.ones_like(t)], axis=1)

    x0 = np.array([a, b, c]) * rng.uniform(0.7, 1.3, 3)
    return residual, jacobian, x0


def range_problem(seed: int):
    """2-D position from ranges to 5 beacons (the trilateration of the notebooks)."""
    rng = np.random.default_rng(seed)
    beacons = rng.uniform(-50, 50, (5, 2))
    p = rng.uniform(-20, 20, 2)
    z = np.linalg.norm(beacons - p, axis=1) + rng.normal(0, 0.1, 5)

    def residual(x):
        return np.linalg.norm(beacons - x, axis=1) - z

    def jacobian(x):
        d = x - beacons
        return d / np.linalg.norm(d, axis=1)[:, None]

    residual.beacons = beacons
    return residual, jacobian, p + rng.normal(0, 10, 2)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("solver", SOLVERS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("make", [exp_problem, range_problem], ids=["exp", "ranges"])
def test_matches_scipy_least_squares(make, solver, seed):
    """Same minimiser as scipy's trust-region reflective solver to 1e-7 (both stop at tight tolerances)."""
    residual, jacobian, x0 = make(seed)
    ref = least_squares(residual, x0, jac=jacobian, method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    if solver is optim.newton:  # pure Newton converges locally: start it near the minimum
        x0 = ref.x + 0.05 * (x0 - ref.x)
    res = solver(residual, jacobian, x0, tol=0.0, rtol=1e-14, xtol=1e-12)
    assert res.converged, res.message
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-7, atol=1e-7)
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)


def test_history_records_every_iterate_and_cost_decreases_for_lm():
    residual, jacobian, x0 = exp_problem(0)
    res = optim.levenberg_marquardt(residual, jacobian, x0)
    np.testing.assert_array_equal(res.history[0].x, x0)
    assert len(res.path) == res.iterations + 1
    assert np.all(np.diff(res.costs) < 0)  # LM only accepts decreasing steps
    assert all(h.mu is not None and h.mu > 0 for h in res.history)
    assert res.costs[-1] == pytest.approx(res.cost)


def test_lm_limits_are_gradient_descent_and_gauss_newton():
    """(J^T J + mu I) dx = -g: mu -> inf gives dx -> -g / mu; mu -> 0 gives the Gauss-Newton step."""
    residual, jacobian, x0 = exp_problem(1)
    J, r = jacobian(x0), residual(x0)
    g = J.T @ r
    d = np.ones(3)
    big = optim.dense_damped_solve(J, r, 1e10, d)
    np.testing.assert_allclose(big * 1e10, -g, rtol=1e-6)
    small = optim.dense_damped_solve(J, r, 1e-12, d)
    gn = np.linalg.solve(J.T @ J, -g)
    np.testing.assert_allclose(small, gn, rtol=1e-8)


def test_sparse_jacobian_gives_the_same_answer():
    residual, jacobian, x0 = exp_problem(2)
    dense = optim.levenberg_marquardt(residual, jacobian, x0)
    sparse = optim.levenberg_marquardt(residual, lambda x: sp.csr_matrix(jacobian(x)), x0)
    np.testing.assert_allclose(sparse.x, dense.x, rtol=1e-10)


def test_marquardt_scaling_is_scale_invariant():
    """With D = diag(J^T J), rescaling an unknown (x1 -> 1000 x1) leaves the iterates unchanged."""
    residual, jacobian, x0 = exp_problem(3)
    s = np.array([1000.0, 1.0, 1.0])
    a = optim.levenberg_marquardt(residual, jacobian, x0, scaling=True, max_iter=5, tol=0, rtol=0, xtol=0, gtol=0)
    b = optim.levenberg_marquardt(lambda y: residual(y / s), lambda y: jacobian(y / s) / s, x0 * s,
                                  scaling=True, max_iter=5, tol=0, rtol=0, xtol=0, gtol=0)
    n = min(len(a.path), len(b.path))  # one may stop a step earlier at rounding level
    assert n >= 4
    np.testing.assert_allclose(b.path[:n] / s, a.path[:n], rtol=1e-9)


def test_newton_exact_hessian_equals_finite_difference_hessian():
    """Newton with the exact Hessian J^T J + sum r_i (I - u_i u_i^T) / ||x - b_i|| and with the
    finite-difference Hessian reach the same minimum; the two Hessians agree to 1e-5 relative."""
    residual, jacobian, x0 = range_problem(4)
    beacons = residual.beacons

    def hessian(x):
        r, J = residual(x), jacobian(x)
        H = J.T @ J
        for ri, ui, bi in zip(r, J, beacons):
            H += ri * (np.eye(2) - np.outer(ui, ui)) / np.linalg.norm(x - bi)
        return H

    exact = optim.newton(residual, jacobian, x0, hessian=hessian)
    fd = optim.newton(residual, jacobian, x0)
    assert exact.converged and fd.converged
    np.testing.assert_allclose(exact.x, fd.x, atol=1e-8)
    np.testing.assert_allclose(optim.numerical_hessian(residual, jacobian, exact.x), hessian(exact.x),
                               rtol=1e-5, atol=1e-6)


def test_newton_from_far_away_can_stop_at_a_saddle_and_says_so():
    residual, jacobian, x0 = exp_problem(5)
    res = optim.newton(residual, jacobian, x0)
    ref = least_squares(residual, x0, jac=jacobian, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    if not np.allclose(res.x, ref.x, atol=1e-6):
        assert not res.converged and "not a minimum" in res.message


def test_gradient_descent_fixed_step_too_large_diverges_with_a_message():
    residual, jacobian, x0 = exp_problem(5)
    res = optim.gradient_descent(residual, jacobian, x0, step=10.0, max_iter=200)
    assert not res.converged
    assert "diverged" in res.message or "max_iter" in res.message


def test_gradient_descent_with_line_search_converges():
    residual, jacobian, x0 = range_problem(6)
    ref = least_squares(residual, x0, jac=jacobian, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    res = optim.gradient_descent(residual, jacobian, x0, step=1.0, line_search=True, max_iter=5000,
                                 tol=0, rtol=1e-15, gtol=1e-10)
    assert res.converged, res.message
    np.testing.assert_allclose(res.x, ref.x, atol=1e-5)


def test_max_iter_gives_converged_false_and_a_message():
    residual, jacobian, x0 = exp_problem(7)
    for solver in (optim.gauss_newton, optim.levenberg_marquardt, optim.gradient_descent, optim.newton):
        res = solver(residual, jacobian, x0, max_iter=1, tol=0, rtol=0, xtol=0, gtol=0)
        assert not res.converged and "max_iter=1" in res.message, solver.__name__


def test_gauss_newton_rank_deficient_jacobian_stops_with_a_message():
    res = optim.gauss_newton(lambda x: np.array([x[0] + x[1] - 1, 2 * (x[0] + x[1]) - 2.5]),
                             lambda x: np.array([[1.0, 1.0], [2.0, 2.0]]), [0.0, 0.0])
    assert not res.converged
    assert "singular" in res.message and "observable" in res.message
    # LM still makes progress on the same problem: the damping regularises J^T J
    lm = optim.levenberg_marquardt(lambda x: np.array([x[0] + x[1] - 1, 2 * (x[0] + x[1]) - 2.5]),
                                   lambda x: np.array([[1.0, 1.0], [2.0, 2.0]]), [0.0, 0.0])
    assert lm.cost < 0.5 * (1 + 2.5**2)


def test_bad_input_gives_clear_errors():
    residual, jacobian, x0 = exp_problem(8)
    with pytest.raises(ValueError, match=r"jacobian\(x\) returned shape \(40, 2\), expected \(m, n\) = \(40, 3\)"):
        optim.levenberg_marquardt(residual, lambda x: jacobian(x)[:, :2], x0)
    with pytest.raises(ValueError, match="residual\\(x0\\) contains NaN"):
        optim.gauss_newton(lambda x: np.array([np.nan, 1.0]), lambda x: np.ones((2, 1)), [0.0])
    with pytest.raises(ValueError, match="x0 contains NaN"):
        optim.gauss_newton(residual, jacobian, [np.nan, 1, 1])
    with pytest.raises(ValueError, match="x0 must be a vector"):
        optim.gauss_newton(residual, jacobian, np.ones((3, 1)))
    with pytest.raises(TypeError, match="callables"):
        optim.gauss_newton(None, jacobian, x0)
    with pytest.raises(ValueError, match="step"):
        optim.gradient_descent(residual, jacobian, x0, step=-1.0)
    with pytest.raises(ValueError, match="mu0"):
        optim.levenberg_marquardt(residual, jacobian, x0, mu0=-1.0)
    with pytest.raises(ValueError, match="jacobian\\(x\\) contains NaN"):
        optim.levenberg_marquardt(residual, lambda x: np.full((40, 3), np.nan), x0)


def test_example_problem_derivatives_match_finite_differences():
    """The shared 2-D problem of notebooks 03-06: J and the exact Hessian against central differences."""
    P = optim.example_problem()
    rng = np.random.default_rng(3)
    for x in rng.uniform(-20, 40, (5, 2)):
        h = 1e-6
        J_fd = np.stack([(P.residual(x + h * e) - P.residual(x - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(P.jacobian(x), J_fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(P.hessian(x), optim.numerical_hessian(P.residual, P.jacobian, x),
                                   rtol=1e-5, atol=1e-6)
        assert P.cost(x) == pytest.approx(0.5 * float(P.residual(x) @ P.residual(x)))
