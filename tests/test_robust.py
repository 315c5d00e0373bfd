"""course_lib.robust: psi and weights against finite differences of rho; IRLS against scipy's robust losses."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import least_squares

from course_lib import robust

LOSSES = [robust.L2(), robust.L1(), robust.Huber(1.345), robust.Cauchy(2.0), robust.GemanMcClure(1.5),
          robust.CauchyLike(1.96)]


@pytest.mark.parametrize("loss", LOSSES, ids=repr)
@settings(max_examples=60, deadline=None)
@given(u=st.floats(-20, 20).filter(lambda v: abs(v) > 1e-3))
def test_psi_is_the_derivative_of_rho_and_weight_is_psi_over_u(loss, u):
    h = 1e-6 * max(1.0, abs(u))
    if isinstance(loss, (robust.Huber, robust.CauchyLike)) and abs(abs(u) - loss.k) < 2 * h:
        return  # rho'' jumps at |u| = k; the central difference straddles it
    fd = (loss.rho(u + h) - loss.rho(u - h)) / (2 * h)
    assert float(loss.psi(u)) == pytest.approx(fd, rel=1e-6, abs=1e-7)
    assert float(loss.weight(u)) == pytest.approx(float(loss.psi(u)) / u, rel=1e-12)
    if not isinstance(loss, robust.L1):  # dpsi = rho'' (L1's is 0 away from u = 0)
        fd2 = (loss.psi(u + h) - loss.psi(u - h)) / (2 * h)
        assert float(loss.dpsi(u)) == pytest.approx(float(fd2), rel=1e-5, abs=1e-6)
    else:
        assert float(loss.dpsi(u)) == 0.0


@pytest.mark.parametrize("spelling", ["cauchy_like", "CauchyLike", "cauchy-like"])
def test_one_registry_gives_every_estimator_the_same_loss_for_a_name(spelling):
    """robust.get is the one lookup: the EKF's model, IRLS and the factor graph's kinds read a name
    through it, so 'cauchy_like' is process.GnssMotionModel's, irls' and FactorKind's CauchyLike."""
    from course_lib import fgo, process

    loss = robust.get(spelling, 2.5)
    assert isinstance(loss, robust.CauchyLike) and loss.k == 2.5
    assert process.GnssMotionModel(loss=spelling, loss_k=2.5).loss_fn() == loss
    kind = fgo.FactorKind("prior", np.array([[0]]), 1, spelling, M=np.ones((1, 1)), c=np.zeros(1))
    assert isinstance(kind.loss, robust.CauchyLike)
    H, z = line_with_outliers()
    assert robust.irls(H, z, spelling).converged
    assert robust.kernel(None) is None and robust.kernel("L2") is None and robust.kernel(robust.L2()) is None
    with pytest.raises(ValueError, match="unknown loss 'tukey'.*CauchyLike"):
        robust.get("tukey")


@pytest.mark.parametrize("loss", LOSSES, ids=repr)
def test_every_loss_is_quadratic_near_zero_except_l1(loss):
    u = 1e-3
    if isinstance(loss, robust.L1):
        assert float(loss.rho(u)) == pytest.approx(u)
    else:
        assert float(loss.rho(u)) == pytest.approx(0.5 * u * u, rel=1e-5)
        assert float(loss.weight(0.0)) == pytest.approx(1.0)


def line_with_outliers(seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 10, 40)
    z = 1.0 + 0.5 * t + rng.normal(0, 0.3, t.size)
    z[[5, 17, 30]] += [8.0, -6.0, 10.0]
    H = np.column_stack([np.ones_like(t), t])
    return H, z


@pytest.mark.parametrize("name,scipy_loss", [("huber", "huber"), ("cauchy", "cauchy")])
def test_irls_matches_scipy_robust_least_squares(name, scipy_loss):
    """scipy's 'huber' and 'cauchy' losses with f_scale = k are exactly Huber(k) and Cauchy(k) here."""
    H, z = line_with_outliers()
    sigma, k = 0.3, 1.5
    loss = robust.get(name, k)
    res = robust.irls(H, z, loss, Sigma=np.full(z.size, sigma**2), tol=1e-13, max_iter=500)
    ref = least_squares(lambda x: (H @ x - z) / sigma, np.zeros(2), loss=scipy_loss, f_scale=k,
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert res.converged
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-7, atol=1e-8)


def test_robust_fit_resists_outliers_where_l2_does_not():
    H, z = line_with_outliers(1)
    l2 = robust.irls(H, z, "L2").x
    for name in ("huber", "cauchy", "gemanmcclure"):
        x = robust.irls(H, z, name, Sigma=np.full(z.size, 0.09)).x
        assert np.abs(x - [1.0, 0.5]).max() < np.abs(l2 - [1.0, 0.5]).max()
        assert np.abs(x - [1.0, 0.5]).max() < 0.3
    w = robust.irls(H, z, "cauchy", Sigma=np.full(z.size, 0.09)).weights
    assert w[[5, 17, 30]].max() < 0.1 < np.median(w)


def test_get_and_bad_input():
    assert isinstance(robust.get("Huber", 2.0), robust.Huber) and robust.get("huber", 2.0).k == 2.0
    assert isinstance(robust.get("L2"), robust.L2)
    with pytest.raises(ValueError, match="unknown loss 'tukey'"):
        robust.get("tukey")
    with pytest.raises(ValueError, match="k \\(kernel width\\) must be a positive number"):
        robust.get("cauchy", -1.0)
    with pytest.raises(ValueError, match="z must have length"):
        robust.irls(np.eye(3), [1.0, 2.0])


@pytest.mark.parametrize("cls", [robust.Huber, robust.Cauchy, robust.GemanMcClure])
@pytest.mark.parametrize("k", [-1.0, 0.0, float("nan"), float("inf")])
def test_non_positive_width_is_a_clear_error(cls, k):
    with pytest.raises(ValueError, match=r"the width k must be a positive number of sigmas"):
        cls(k)
    with pytest.raises(TypeError, match="must be a number"):
        cls("wide")


def test_irls_result_fields_and_stopping_rule():
    """cost = sum rho(u) at x; path = the iterates; converged only when the scaled step test holds,
    which it does at the minimiser of the robust cost (checked with scipy.optimize.minimize)."""
    from scipy.optimize import minimize

    from course_lib import optim

    H, z = line_with_outliers(2)
    sigma = 0.3
    res = robust.irls(H, z, "cauchy", Sigma=np.full(z.size, sigma**2))
    assert res.converged and res.status == optim.Status.CONVERGED and "step test" in res.message
    u = (z - H @ res.x) / sigma
    assert res.cost == pytest.approx(float(np.sum(robust.Cauchy().rho(u))), rel=1e-12)
    assert res.path.shape == (res.iterations + 1, 2)
    np.testing.assert_array_equal(res.path[-1], res.x)
    np.testing.assert_array_equal(res.cov, res.Sigma_x)
    ref = minimize(lambda x: float(np.sum(robust.Cauchy().rho((z - H @ x) / sigma))), res.path[0],
                   method="BFGS", options={"gtol": 1e-10})
    assert res.cost <= ref.fun * (1 + 1e-10)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-5)
    short = robust.irls(H, z, "cauchy", Sigma=np.full(z.size, sigma**2), max_iter=1)
    assert not short.converged and short.status == optim.Status.MAX_ITER and "max_iter=1" in short.message
    with pytest.raises(ValueError, match="tol must be a non-negative number"):
        robust.irls(H, z, tol=-1)
