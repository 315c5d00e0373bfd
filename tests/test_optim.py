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
    res = optim.gradient_descent(residual, jacobian, x0, step=1.0, line_search=True, max_iter=5000, tol=1e-8)
    assert res.converged, res.message
    np.testing.assert_allclose(res.x, ref.x, atol=1e-5)
    # at the default tol=1e-10 the Armijo test can no longer see a decrease of the cost (it is flat to
    # rounding) before the step test holds: gradient descent says so instead of claiming convergence
    tight = optim.gradient_descent(residual, jacobian, x0, step=1.0, line_search=True, max_iter=5000)
    assert tight.converged or tight.status == optim.Status.STALLED, tight.message
    np.testing.assert_allclose(tight.x, ref.x, atol=1e-6)


def test_max_iter_gives_converged_false_and_a_message():
    residual, jacobian, x0 = exp_problem(7)
    for solver in (optim.gauss_newton, optim.levenberg_marquardt, optim.gradient_descent, optim.newton):
        res = solver(residual, jacobian, x0, max_iter=1, tol=0, rtol=0, xtol=0, gtol=0)
        assert not res.converged and "max_iter=1" in res.message, solver.__name__


def test_rank_deficient_problem_gives_converged_false_and_a_message():
    """Only x_1 + x_2 is observable: GN cannot solve J^T J dx = -g; LM's damping regularises it and
    reaches the (non-unique) minimum of the cost, but the answer is not determined: SINGULAR."""
    residual = lambda x: np.array([x[0] + x[1] - 1, 2 * (x[0] + x[1]) - 2.5])  # noqa: E731
    jacobian = lambda x: np.array([[1.0, 1.0], [2.0, 2.0]])  # noqa: E731
    res = optim.gauss_newton(residual, jacobian, [0.0, 0.0])
    assert not res.converged and res.status == optim.Status.SINGULAR
    assert "singular" in res.message and "observable" in res.message
    lm = optim.levenberg_marquardt(residual, jacobian, [0.0, 0.0])
    ref = least_squares(residual, [0.0, 0.0], jac=jacobian, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert lm.cost == pytest.approx(ref.cost, rel=1e-9)  # the minimum of the cost is reached...
    assert not lm.converged and lm.status == optim.Status.SINGULAR  # ...but x is not determined by it
    assert "rank deficient" in lm.message and "not observable" in lm.message
    assert np.all(np.isinf(np.diag(lm.cov)))
    for solver in (optim.gradient_descent, optim.newton):
        res = solver(residual, jacobian, [0.0, 0.0], **({"step": 0.05} if solver is optim.gradient_descent else {}))
        assert not res.converged and res.message, solver.__name__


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
    for solver in (optim.gauss_newton, optim.levenberg_marquardt, optim.gradient_descent, optim.newton):
        with pytest.raises(ValueError, match=r"x0 must hold at least one unknown, got an empty array"):
            solver(lambda x: np.ones(2), lambda x: np.zeros((2, 0)), [])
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


# ---- stopping rules that mean convergence ----------------------------------------------------------

# NIST StRD Misra1a (public domain): y = b1 (1 - exp(-b2 x)), 14 observations, certified values
MISRA1A_Y = np.array([10.07, 14.73, 17.94, 23.93, 29.61, 35.18, 40.02, 44.82, 50.76, 55.05, 61.01, 66.40,
                      75.47, 81.78])
MISRA1A_X = np.array([77.6, 114.9, 141.1, 190.8, 239.9, 289.0, 332.8, 378.4, 434.8, 477.3, 536.8, 593.1,
                      689.1, 760.0])
MISRA1A_CERTIFIED = np.array([2.3894212918e02, 5.5015643181e-04])


def misra1a_residual(b):
    return b[0] * (1.0 - np.exp(-b[1] * MISRA1A_X)) - MISRA1A_Y


def misra1a_jacobian(b):
    e = np.exp(-b[1] * MISRA1A_X)
    return np.stack([1.0 - e, b[0] * MISRA1A_X * e], axis=1)


def test_misra1a_start_1_at_defaults_reaches_six_digits():
    """x0 = (500, 1e-4): an unscaled step test stopped here after 3 iterations with not one correct
    digit and converged=True. The scaled tests keep going until the answer is right."""
    res = optim.levenberg_marquardt(misra1a_residual, misra1a_jacobian, [500.0, 1e-4])
    assert res.converged and res.status == optim.Status.CONVERGED, res.message
    lre = -np.log10(np.max(np.abs(res.x - MISRA1A_CERTIFIED) / np.abs(MISRA1A_CERTIFIED)))
    assert lre >= 6, (lre, res.x)
    assert "converged:" in res.message and "||g||_inf" in res.message


def test_a_small_damped_step_is_not_convergence():
    """After rejected trials the LM step is tiny although the minimum is far: with a huge mu0 the
    first steps are 1e-12 of x, yet the solver carries on (or says it did not converge)."""
    for mu0 in (1e12, 1e16):
        res = optim.levenberg_marquardt(misra1a_residual, misra1a_jacobian, [500.0, 1e-4], mu0=mu0, max_iter=5)
        far = np.max(np.abs(res.x - MISRA1A_CERTIFIED) / MISRA1A_CERTIFIED) > 1e-3
        assert not (far and res.converged), res.message
    for solver in (optim.gauss_newton, optim.levenberg_marquardt, optim.newton):
        res = solver(misra1a_residual, misra1a_jacobian, [500.0, 1e-4], max_iter=2)
        assert not res.converged and res.status == optim.Status.MAX_ITER and "max_iter=2" in res.message


def test_every_result_carries_status_and_the_measures():
    residual, jacobian, x0 = exp_problem(11)
    for solver in (optim.gauss_newton, optim.levenberg_marquardt, optim.newton):
        res = solver(residual, jacobian, x0)
        assert isinstance(res.status, optim.Status) and res.converged == (res.status == "converged")
        assert res.converged, res.message
        assert res.grad_cos <= 1e-10 or res.step_rel <= 1e-10
        J = jacobian(res.x)
        np.testing.assert_allclose(res.cov, np.linalg.inv(J.T @ J), rtol=1e-8)


def test_tol_sets_both_tests_and_zero_never_converges():
    residual, jacobian, x0 = exp_problem(12)
    res = optim.levenberg_marquardt(residual, jacobian, x0, tol=0.0)
    assert not res.converged and res.status in (optim.Status.STALLED, optim.Status.MAX_ITER)
    assert "gtol=0" in res.message and "xtol=0" in res.message
    loose = optim.levenberg_marquardt(residual, jacobian, x0, tol=1e-4)
    assert loose.converged and loose.iterations <= res.iterations
    with pytest.raises(ValueError, match="tol must be a non-negative number"):
        optim.gauss_newton(residual, jacobian, x0, tol=-1.0)


# ---- the Jacobian check -----------------------------------------------------------------------------

OPPOSITE = "the Jacobian has the opposite sign of the residual's derivative: with r = z - h(x), J = -H"


@pytest.mark.parametrize("solver", [optim.gauss_newton, optim.levenberg_marquardt, optim.gradient_descent,
                                    optim.newton], ids=lambda f: f.__name__)
def test_wrong_sign_jacobian_raises_in_every_solver(solver):
    """r = z - H x with J = H (the sign the linear-LS notation invites) is caught before iterating."""
    P = optim.example_problem()
    with pytest.raises(optim.JacobianError, match="opposite sign") as info:
        solver(lambda x: -P.residual(x), P.jacobian, P.x0_m)
    assert OPPOSITE in str(info.value).replace("The Jacobian", "the Jacobian")
    assert info.value.check.opposite_sign and not info.value.check.ok
    solver(lambda x: -P.residual(x), P.jacobian, P.x0_m, check_jacobian=False, max_iter=1)  # opted out


def test_check_jacobian_names_the_worst_column_and_its_error():
    residual, jacobian, x0 = exp_problem(13)

    def wrong(x):  # d/db of a exp(-b t) without the factor t
        J = jacobian(x)
        J[:, 1] = -x[0] * np.exp(-x[1] * np.linspace(0, 4, 40))
        return J

    with pytest.raises(optim.JacobianError, match=r"worst column 1 \(unknown x\[1\]\): relative error") as info:
        optim.levenberg_marquardt(residual, wrong, x0)
    assert info.value.check.worst == 1 and info.value.check.max_error > 0.1
    assert "opposite sign" not in str(info.value)
    ok = optim.check_jacobian(residual, jacobian, x0)
    assert ok.ok and ok.max_error < 1e-6 and ok.columns.tolist() == [0, 1, 2]
    # one flipped column is named as such
    flipped = optim.check_jacobian(residual, lambda x: jacobian(x) * [1, 1, -1], x0, raise_error=False)
    assert not flipped.ok and flipped.worst == 2 and "Column(s) [2] have the opposite sign" in flipped.message


def test_check_jacobian_sparse_subset_and_cheap_mode():
    """Sparse J, a column subset and random directional probes (2 k residual calls, any n)."""
    rng = np.random.default_rng(5)
    n = 400
    A = sp.random(800, n, density=0.01, random_state=5, format="csr") + sp.eye(800, n, format="csr")
    z = rng.normal(size=800)

    def residual(x):
        return A @ x + 0.1 * (A @ x) ** 3 - z

    def jacobian(x):
        return sp.diags(1.0 + 0.3 * (A @ x) ** 2) @ A

    x = rng.normal(size=n)
    assert optim.check_jacobian(residual, jacobian, x, columns=[0, 17, 399]).ok
    assert optim.check_jacobian(residual, jacobian, x, directions=3).ok
    bad = optim.check_jacobian(residual, lambda x: -jacobian(x), x, directions=3, raise_error=False)
    assert not bad.ok and bad.opposite_sign and OPPOSITE in bad.message.replace("The", "the")
    one_col = lambda x: (jacobian(x).tolil() * 1.0).tocsr()  # noqa: E731
    def wrong_col(x):
        J = one_col(x).tolil()
        J[:, 17] = 0.5 * J[:, 17]
        return J.tocsr()
    assert not optim.check_jacobian(residual, wrong_col, x, directions=4, raise_error=False).ok
    chk = optim.check_jacobian(residual, wrong_col, x, columns=[3, 17], raise_error=False)
    assert not chk.ok and chk.worst == 17
    # above 200 unknowns the solvers skip the check by default; check_jacobian=True forces it
    with pytest.raises(optim.JacobianError):
        optim.levenberg_marquardt(residual, lambda x: -jacobian(x), x, check_jacobian=True, max_iter=1)
    optim.levenberg_marquardt(residual, lambda x: -jacobian(x), x, max_iter=1)


# ---- well-posed random problems: LM at defaults reaches scipy's cost ---------------------------------

from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def _exp_sum(params, t):
    a, b = params[0::2], params[1::2]
    E = np.exp(-np.outer(t, b))
    f = E @ a
    J = np.empty((t.size, params.size))
    J[:, 0::2] = E
    J[:, 1::2] = -(t[:, None] * E) * a
    return f, J


def _rational(params, t):
    p, q = params[:3], params[3:]
    num = p[0] + p[1] * t + p[2] * t**2
    den = 1.0 + q[0] * t + q[1] * t**2
    f = num / den
    J = np.stack([1 / den, t / den, t**2 / den, -f * t / den, -f * t**2 / den], axis=1)
    return f, J


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["exp2", "exp3", "rational"]), seed=st.integers(0, 2**31 - 1),
       noise=st.sampled_from([1e-4, 1e-3, 1e-2]), offset=st.floats(0.05, 0.3))
def test_lm_at_defaults_matches_scipy_cost_on_well_posed_problems(kind, seed, noise, offset):
    """Random exponential sums (decay rates well apart) and rational functions (positive coefficients,
    pole-free on [0, 1], and so is the fit),
    with noise, started 5-30 % away from the truth: LM with no tolerance passed reaches the cost of
    scipy's MINPACK LM at tight tolerances to 1e-8 relative (never above it), and says converged."""
    rng = np.random.default_rng(seed)
    if kind == "rational":  # small residuals: with 1 % noise Gauss-Newton is locally divergent here
        noise = min(noise, 1e-3)
        model, t = _rational, np.linspace(0.0, 1.0, 40)
        truth = np.concatenate([rng.uniform(1.0, 3.0, 3), rng.uniform(0.2, 0.8, 2)])
    else:
        k = 2 if kind == "exp2" else 3
        model, t = _exp_sum, np.linspace(0.0, 5.0, 40)
        rates = np.array([0.3, 1.5, 6.0][:k]) * rng.uniform(0.8, 1.25, k)
        truth = np.ravel(np.column_stack([rng.uniform(1.0, 3.0, k), rates]))
    y = model(truth, t)[0] + noise * rng.standard_normal(t.size)
    x0 = truth * (1 + offset * rng.choice([-1, 1], truth.size))

    def residual(x):
        return model(x, t)[0] - y

    def jacobian(x):
        return model(x, t)[1]

    with np.errstate(all="ignore"):
        ref = least_squares(residual, x0, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        res = optim.levenberg_marquardt(residual, jacobian, x0)
    if kind == "rational":  # well-posed: the least-squares fit has no pole on [0, 1]
        tt = np.linspace(0.0, 1.0, 201)
        assume(np.min(1.0 + ref.x[3] * tt + ref.x[4] * tt**2) > 0.1)
    assert res.converged, res.message
    # the same cost to 1e-8, or a lower one (from 30 % off, scipy sometimes settles in a worse valley)
    assert res.cost <= ref.cost * (1 + 1e-8), (res.message, res.cost, ref.cost)
