"""course_lib.rtk: LAMBDA against RTKLIB (pyrtklib), DD formation by hand, the real GEONET baseline
against the README's reference and RTKLIB's figures, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from course_lib import rtk
from course_lib.gnss import BDS, GPS

pyrtklib = pytest.importorskip("pyrtklib")


def rtklib_lambda(a, Q, m=2):
    """RTKLIB's lambda() through pyrtklib: candidates (m, n) best first and their squared norms."""
    n = a.size
    A, QQ = pyrtklib.Arr1Ddouble(n), pyrtklib.Arr1Ddouble(n * n)
    F, s = pyrtklib.Arr1Ddouble(n * m), pyrtklib.Arr1Ddouble(m)
    for i in range(n):
        A[i] = a[i]
    for i, v in enumerate(Q.T.ravel()):  # column-major
        QQ[i] = v
    info = getattr(pyrtklib, "lambda")(n, m, A, QQ, F, s)
    assert info == 0
    return (np.array([[F[j * n + i] for i in range(n)] for j in range(m)]), np.array([s[j] for j in range(m)]))


def test_lambda_matches_rtklib_on_200_random_problems():
    rng = np.random.default_rng(15)
    for trial in range(200):
        n = int(rng.integers(2, 13))
        M = rng.standard_normal((n, n))
        Q = M @ M.T * rng.uniform(0.01, 1.0) + 1e-3 * np.eye(n)
        a = rng.uniform(-50.0, 50.0, n)
        ours = rtk.lambda_search(a, Q, candidates=2)
        F, s = rtklib_lambda(a, Q)
        # RTKLIB returns Z^-T z unrounded (1e-13 off integers): same integers after rounding
        np.testing.assert_array_equal(ours.candidates, np.round(F), err_msg=f"trial {trial}, n={n}")
        np.testing.assert_allclose(ours.sq_norms, s, rtol=1e-8, err_msg=f"trial {trial}, n={n}")
        assert ours.ratio == pytest.approx(s[1] / s[0], rel=1e-8)


def test_lambda_rtklib_unit_test_case():
    """RTKLIB's own test (test/utest/t_lambda.c): 6 ambiguities, the expected integers."""
    a = np.array([1585184.171, -6716599.430, 3915742.905, 7627233.455, 9565990.879, 989457273.200])
    Q = np.full((6, 6), 0.112202)
    np.fill_diagonal(Q, 0.227134)
    Q[5, :5] = Q[:5, 5] = 0.103473
    Q[5, 5] = 0.434339
    res = rtk.lambda_search(a, Q)
    expected_best = [1585184, -6716599, 3915743, 7627234, 9565991, 989457273]
    expected_second = [1585184, -6716600, 3915743, 7627233, 9565991, 989457273]
    np.testing.assert_array_equal(res.candidates[0], expected_best)
    np.testing.assert_array_equal(res.candidates[1], expected_second)
    F, s = rtklib_lambda(a, Q)
    np.testing.assert_allclose(res.sq_norms, s, rtol=1e-6)  # RTKLIB searches around 1e9: rounding


def test_decorrelation_is_unimodular_and_reduces():
    rng = np.random.default_rng(3)
    M = rng.standard_normal((5, 5))
    Q = M @ M.T + 0.01 * np.eye(5)
    Z, L, d = rtk.decorrelate(Q)
    assert np.allclose(Z, np.round(Z)) and abs(abs(np.linalg.det(Z)) - 1.0) < 1e-9
    np.testing.assert_allclose(Z.T @ Q @ Z, L.T @ np.diag(d) @ L, rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(np.tril(L, -1)) <= 0.5 + 1e-12)  # integer Gauss transformations done
    # decorrelation: the condition number of the search space does not grow
    assert np.linalg.cond(Z.T @ Q @ Z) <= np.linalg.cond(Q)


def test_lambda_brute_force_small():
    """n = 2: the best vector is the minimum over an exhaustive grid."""
    a = np.array([3.3, -1.6])
    Q = np.array([[0.9, 0.85], [0.85, 0.9]])
    res = rtk.lambda_search(a, Q, candidates=3)
    Qi = np.linalg.inv(Q)
    grid = np.array([[i, j] for i in range(-10, 15) for j in range(-15, 10)], dtype=float)
    d = np.einsum("ij,jk,ik->i", grid - a, Qi, grid - a)
    order = np.argsort(d)[:3]
    np.testing.assert_array_equal(res.candidates, grid[order])
    np.testing.assert_allclose(res.sq_norms, d[order], rtol=1e-10)


@pytest.mark.parametrize("Q, match", [
    (np.array([[1.0, 2.0], [2.0, 1.0]]), "positive definite"),
    (np.array([[1.0, 0.0], [0.1, 1.0]]), "symmetric"),
    (np.eye(3), "shape"),
])
def test_lambda_bad_q(Q, match):
    with pytest.raises(ValueError, match=match):
        rtk.lambda_search(np.array([0.2, 0.4]), Q)


def test_lambda_bad_a():
    with pytest.raises(ValueError, match="a_float"):
        rtk.lambda_search(np.array([np.nan, 0.4]), np.eye(2))
    with pytest.raises(ValueError, match="candidates"):
        rtk.lambda_search(np.array([0.1, 0.4]), np.eye(2), candidates=0)


def test_dd_by_hand():
    """Three GPS and two BeiDou satellites; references: the highest of each constellation."""
    system = np.array([GPS, GPS, BDS, GPS, BDS])
    el = np.array([30.0, 70.0, 40.0, 20.0, 60.0])
    ref = rtk.reference_satellites(system, el)
    assert ref == {GPS: 1, BDS: 4}
    D, others = rtk.dd_operator(system, ref)
    np.testing.assert_array_equal(others, [0, 2, 3])
    rover = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    base = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    sd = rtk.single_difference(rover, base)  # 9, 18, 27, 36, 45
    np.testing.assert_array_equal(rtk.double_difference(sd, D), [9 - 18, 27 - 45, 36 - 18])
    sig = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    C = rtk.dd_covariance(D, sig)
    # var(sd0 - sd1) = 1 + 4; cov(dd0, dd2) = var(sd1) = 4 (the shared reference); GPS-BDS rows independent
    np.testing.assert_allclose(C, [[5.0, 0.0, 4.0], [0.0, 34.0, 0.0], [4.0, 0.0, 20.0]])


def test_fix_and_partial_fix():
    rng = np.random.default_rng(7)
    a_true = rng.integers(-20, 20, 6).astype(float)
    M = rng.standard_normal((6, 6))
    Q = 1e-3 * (M @ M.T + np.eye(6))
    a = a_true + rng.multivariate_normal(np.zeros(6), Q)
    fr = rtk.fix_ambiguities(a, Q, ratio_threshold=3.0)
    assert fr.fixed and np.array_equal(fr.a_fixed, a_true)
    # one ambiguity hopeless (variance 10 cycles^2, half-way between integers): full fixing fails,
    # partial fixing drops it and fixes the others
    Q2 = Q.copy()
    Q2[5, :] = Q2[:, 5] = 0.0
    Q2[5, 5] = 10.0
    a2 = a.copy()
    a2[5] = a_true[5] + 0.5
    assert not rtk.fix_ambiguities(a2, Q2, ratio_threshold=3.0).fixed
    fp = rtk.fix_ambiguities(a2, Q2, ratio_threshold=3.0, partial=True)
    assert fp.fixed and not fp.used[5] and fp.n_fixed == 5
    np.testing.assert_array_equal(fp.a_fixed[:5], a_true[:5])


# ---- the real baseline ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def baseline():
    from datapaths import require_data

    from course_lib import rtk_data
    folder = require_data("real", "rtklib")
    return rtk_data.load_rtk_baseline(data_dir=folder.parent.parent)


@pytest.mark.data
def test_baseline_reading(baseline):
    m = baseline
    assert m.n_epochs == 120 and m.time_ns.dtype == np.int64
    # the tags are read exactly: 00:05:59.999 GPST is tow 518759.999 s
    assert int(m.time_ns[12] % 10 ** 9) == 999_000_000 or int(m.meta["base_time_ns"][12] % 10 ** 9) == 999_000_000
    assert np.all(m.week == 1316)
    assert m.usable(15.0).sum(axis=1).min() >= 5


@pytest.mark.data
@pytest.mark.parametrize("solver", [rtk.rtk_ekf, rtk.rtk_fgo])
def test_baseline_fix_rate_and_errors(baseline, solver):
    """Targets: validated fix rate >= 90 % with no wrong fix (> 10 cm), fixed epochs <= 2 cm mean 3D
    error, float <= 0.15 m (RTKLIB: 99.1 % of its 115 epochs, 0.008 m, 0.101 m). The epochs not
    fixed say why: GDOP above 30 (RTKLIB refuses those too) or ambiguities not yet locked."""
    res = solver(baseline)
    truth = baseline.truth_pos_ecef_m
    assert res.converged, res.message
    assert res.fix_rate >= 0.90 and res.wrong_fixes(truth) == 0
    assert set(res.fix_status[~res.fixed]) <= {"gdop", "satellites"}
    assert np.nanmean(res.errors_3d_m(truth, "fixed")) <= 0.02
    assert np.nanmean(res.errors_3d_m(truth, "float")) <= 0.15


@pytest.mark.data
def test_baseline_slips_from_lli(baseline):
    m = baseline
    m2 = m.select_epochs(0, m.n_epochs)
    m2.lli_rover = m.lli_rover.copy()
    k, s = 60, int(np.flatnonzero(m.usable(15.0)[60])[0])
    m2.lli_rover[k, s] = 1
    slips = rtk.detect_cycle_slips(m2)
    assert slips[k, s] and not rtk.detect_cycle_slips(m)[k, s]


@pytest.mark.data
def test_baseline_slip_from_phase_jump(baseline):
    """A 3-cycle jump without LLI is found by the time-differenced SD phase test."""
    m = baseline.select_epochs(0, baseline.n_epochs)
    m.phase_rover_cyc = baseline.phase_rover_cyc.copy()
    s = int(np.flatnonzero(m.usable(15.0)[70])[1])
    m.phase_rover_cyc[70:, s] += 3.0
    slips = rtk.detect_cycle_slips(m)
    assert slips[70, s]
    assert slips[1:].sum() == rtk.detect_cycle_slips(baseline)[1:].sum() + 1


def test_rtk_data_errors(tmp_path):
    from course_lib import rtk_data
    with pytest.raises(FileNotFoundError):
        rtk_data.read_carrier_obs(tmp_path / "missing.05o")


@pytest.mark.data
def test_no_common_epochs(tmp_path, baseline):
    from datapaths import require_data

    from course_lib import rtk_data
    folder = require_data("real", "rtklib")
    text = (folder / "30400920.05o").read_text()
    shifted = text.replace(" 05  4  2  0", " 05  4  3  0")  # the base one day later
    (tmp_path / "base.05o").write_text(shifted)
    with pytest.raises(ValueError, match="no common epochs"):
        rtk_data.load_rtk_pair(folder / "07590920.05o", tmp_path / "base.05o", folder / "07590920.05n")


def test_config_errors():
    with pytest.raises(ValueError, match="sigma_phase_m"):
        rtk.RtkConfig(sigma_phase_m=-1.0)
    with pytest.raises(ValueError, match="unknown loss"):
        rtk.RtkConfig(loss="nope")


# ---- simulated canyon -------------------------------------------------------------------------

def test_rtk_scenario_truth_is_consistent():
    """At the true position and true integers, DD phase residuals are millimetres on LOS rows."""
    from course_lib.scenarios_rtk import rtk_scenario
    sc = rtk_scenario(4, duration_s=30.0, canyon=False)
    m = sc.rtk
    use = m.usable(15.0)
    assert m.time_ns.dtype == np.int64 and sc.baseline_m == 1000.0
    for k in (0, 15, 29):
        idx = np.flatnonzero(use[k])
        obs = rtk.dd_observation(m, k, idx, m.truth_pos_ecef_m[k], m.truth_sd_ambiguity[k, idx],
                                 sigma_phase_m=0.003, sigma_pr_m=0.3)
        assert np.max(np.abs(obs.r[:obs.n_dd])) < 0.08  # mm noise + cm multipath + 1 ppm atmosphere
        assert np.sqrt(np.mean(obs.r[obs.n_dd:] ** 2)) < 5.0  # metre-level code (C/N0 and elevation model)


def test_rtk_scenario_slips_found():
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(5, duration_s=60.0).rtk
    true = m.meta["truth_slips"] & m.usable(15.0)
    found = rtk.detect_cycle_slips(m)
    assert true.sum() > 0
    assert (found & true).sum() >= 0.8 * true.sum()


def test_canyon_fgo_float_beats_ekf_over_seeds():
    """The paper's claim, on simulated canyon drives: batch FGO float error below EKF float error
    on the mean over the seeds (same models and Cauchy kernel on both)."""
    from course_lib.scenarios_rtk import rtk_scenario
    cfg = rtk.RtkConfig(accel_psd_h_m2ps3=1.0, accel_psd_v_m2ps3=0.1, loss="cauchy", loss_k=2.3849)
    e_ekf, e_fgo = [], []
    for seed in range(3):
        m = rtk_scenario(seed, duration_s=60.0).rtk
        e_ekf.append(np.nanmean(rtk.rtk_ekf(m, cfg).errors_3d_m(m.truth_pos_ecef_m, "float")))
        e_fgo.append(np.nanmean(rtk.rtk_fgo(m, cfg).errors_3d_m(m.truth_pos_ecef_m, "float")))
    assert np.mean(e_fgo) < np.mean(e_ekf)


def test_too_few_satellites_error():
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=20.0, canyon=False).rtk
    idx = np.flatnonzero(m.usable(15.0)[0])[:3]
    with pytest.raises(ValueError, match="fewer than 4"):
        rtk.dd_code_position(m, 0, idx)


@pytest.mark.data
def test_sliding_window_newest_epoch_equals_ekf(baseline):
    """With exact marginalization the window's newest state is the filter's: the sliding-window
    graph and the EKF share models, so their float positions agree to a millimetre, and a window
    of 3 gives the same as a window of 10."""
    ekf = rtk.rtk_ekf(baseline)
    w3 = rtk.rtk_fgo_window(baseline, 3, iterations=5)
    w10 = rtk.rtk_fgo_window(baseline, 10, iterations=5)
    assert w10.converged, w10.message
    d = np.linalg.norm(w10.x_float[:, :3] - ekf.x_float[:, :3], axis=1)
    # the EKF's first update is one Gauss-Newton step from the code solution, the window iterates
    assert d[0] < 0.01 and np.nanmax(d[1:]) < 1e-3
    assert np.nanmax(np.linalg.norm(w3.x_float[:, :3] - w10.x_float[:, :3], axis=1)) < 1e-3
    assert w10.fix_rate >= 0.90 and w10.wrong_fixes(baseline.truth_pos_ecef_m) == 0


def test_window_bad_input(baseline=None):
    with pytest.raises(ValueError, match="window"):
        rtk.rtk_fgo_window(None, 1)


@pytest.mark.data
def test_rinex3_epoch_tags_exact():
    """RINEX 3.03 (the u-blox file of the Hong Kong drive): its odd epoch tags (x.997 s ...) are read
    exactly, as integer nanoseconds, straight from the epoch lines."""
    from datapaths import require_data

    from course_lib import rtk_data
    path = require_data("real", "graphgnsslib", "gps_solution_TST", "COM3_190428_124409.obs")
    t = rtk_data.epoch_tags_ns(path)
    assert t.dtype == np.int64 and t.size == 1760
    # 2019-04-28 12:44:33.997 GPST: GPS week 2051, tow 45873.997 s
    assert t[0] == (2051 * 604_800 + 45_873) * 10 ** 9 + 997_000_000
    assert np.all(t % 1_000_000 == 0)


def test_graphs_catch_a_wrong_sign_jacobian(monkeypatch):
    """A DD factor kind whose position Jacobian has the wrong sign is caught before any iteration,
    by the batch graph and by the window (course_lib.fgo.check_graph_jacobian)."""
    from course_lib import optim
    from course_lib.rtk import graph as rtk_graph
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=10.0, canyon=False).rtk
    assert rtk.rtk_fgo(m).converged and rtk.rtk_fgo_window(m, 3).converged
    real = rtk_graph.eval_dd

    def wrong(x, cols, data):
        r, vals = real(x, cols, data)
        vals = vals.copy()
        vals[:, :3] *= -1.0
        return r, vals

    monkeypatch.setattr(rtk_graph, "eval_dd", wrong)
    with pytest.raises(optim.JacobianError):
        rtk.rtk_fgo(m)
    with pytest.raises(optim.JacobianError):
        rtk.rtk_fgo_window(m, 3)


def test_graphs_say_why_they_stopped():
    """converged=True only where the scaled step or gradient test holds; every other stop names its
    rule (max_iter, too few window steps), and the batch's converged point has a small gradient."""
    from course_lib.optim import Status
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=10.0, canyon=False).rtk
    ok = rtk.rtk_fgo(m, loss="huber")
    assert ok.converged and ok.status is Status.CONVERGED and "test" in ok.message
    early = rtk.rtk_fgo(m, max_iter=0, check_jacobian=False)
    assert not early.converged and early.status is Status.MAX_ITER and "max_iter=0" in early.message
    short = rtk.rtk_fgo_window(m, 5, iterations=0, check_jacobian=False)
    assert not short.converged and short.status is Status.MAX_ITER and "without passing" in short.message
    with pytest.raises(ValueError, match="tol"):
        rtk.rtk_fgo(m, tol=-1.0)


# ---- validation of fixes ------------------------------------------------------------------------

@pytest.mark.data
def test_gdop_limit_refuses_bad_geometry(baseline):
    """The epochs of GDOP above 30 are refused ("gdop"); with the limit lifted they are fixed and
    their Up errors reach centimetres beyond the rest (the reason RTKLIB refuses them)."""
    truth = baseline.truth_pos_ecef_m
    ok = rtk.rtk_fgo(baseline)
    bad = ok.fix_status == "gdop"
    assert 3 <= bad.sum() <= 10 and not ok.fixed[bad].any()
    loose = rtk.rtk_fgo(baseline, max_gdop=1e9)
    assert loose.fixed[bad].all()
    e = loose.errors_3d_m(truth, "fixed")
    assert np.nanmean(e[bad]) > 3 * np.nanmean(e[ok.fixed])


def test_gdop_of_a_planted_geometry():
    """GDOP: five satellites spread over the sky against five bunched in one direction."""
    el = np.radians([80, 30, 30, 30, 30])
    az = np.radians([0, 0, 90, 180, 270])
    los = np.column_stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    spread = rtk.gdop(los, np.zeros(5))
    bunched = rtk.gdop(los[[1]] + 1e-3 * np.random.default_rng(1).standard_normal((5, 3)), np.zeros(5))
    assert 1.0 < spread < 5.0 and bunched > 30.0
    assert rtk.gdop(los[:3], np.zeros(3)) == np.inf


@pytest.mark.data
def test_planted_wrong_integers_fail_the_chi_square_test(baseline):
    """At a fixed epoch of the real baseline: the integers LAMBDA found pass every test; the same
    vector with one DD ambiguity off by one cycle fails the chi-square test of the fixed residuals
    and leaves the epoch float."""
    from course_lib.rtk.fgo import arcs_of
    m = baseline
    cfg = rtk.RtkConfig()
    res = rtk.rtk_fgo(m)
    k = 60
    assert res.fixed[k]
    use, _, arc, _ = arcs_of(m, cfg)
    idx = np.flatnonzero(use[k])
    # the DD integers of epoch k from the fixed position, and SD ambiguities with D a_sd = them
    lam = rtk.WAVELENGTH_L1_M
    h, _ = rtk.sd_ranges(m, k, idx, res.x[k, :3])
    sd_phi = lam * rtk.single_difference(m.phase_rover_cyc[k, idx], m.phase_base_cyc[k, idx])
    D, others = rtk.dd_operator(m.system[idx], rtk.reference_satellites(m.system[idx], m.el_deg[k, idx]))
    a_true = np.round(D @ (sd_phi - h) / lam)
    a_sd = np.zeros(idx.size)
    a_sd[others] = a_true
    obs = rtk.dd_observation(m, k, idx, res.x[k, :3], a_sd, sigma_phase_m=cfg.sigma_phase_m,
                             sigma_pr_m=cfg.sigma_pr_m, use_code=False)
    n, x0 = idx.size, res.x[k]
    args = (x0, np.eye(6) * 1e-4, a_sd, np.eye(n) * 1e-4, np.zeros((6, n)), cfg)
    good, _, _ = rtk.fix_epoch(obs, *args, a_fixed_given=a_true)
    assert good.fixed and good.status == "fixed" and good.chi2 < good.chi2_limit
    wrong = a_true.copy()
    wrong[0] += 1.0
    bad, xb, _ = rtk.fix_epoch(obs, *args, a_fixed_given=wrong)
    assert not bad.fixed and bad.status == "chi-square" and bad.chi2 > 10 * bad.chi2_limit
    np.testing.assert_array_equal(xb, x0)


def test_validation_tests_in_order():
    """Each test can refuse a fix and names itself: too few eligible satellites (AR elevation mask,
    lock count), the ratio test, the failure-rate option; a clean fix passes all."""
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=20.0, canyon=False).rtk
    ok = rtk.rtk_ekf(m)
    assert ok.fixed[-5:].all() and ok.wrong_fixes(m.truth_pos_ecef_m) == 0
    assert set(ok.fix_status) <= {"fixed", "satellites", "ratio", "chi-square"}
    assert (ok.fix_status[:4] == "satellites").all()              # locked < 5 epochs
    high = rtk.rtk_ekf(m, ar_elevation_mask_deg=89.0)
    assert not high.fixed.any() and (high.fix_status == "satellites").all()
    strict = rtk.rtk_ekf(m, ratio_threshold=1e12)
    assert not strict.fixed.any() and "ratio" in set(strict.fix_status)
    # float ambiguities exactly at the true integers (ratio infinite) but imprecise (0.3 cycles):
    # the ratio test passes, the failure-rate test from their covariance refuses
    k = 5
    idx = np.flatnonzero(m.usable(15.0)[k])
    a_sd = m.truth_sd_ambiguity[k, idx]
    obs = rtk.dd_observation(m, k, idx, m.truth_pos_ecef_m[k], a_sd, sigma_phase_m=0.003, sigma_pr_m=0.3,
                             use_code=False)
    x0 = np.r_[m.truth_pos_ecef_m[k], 0, 0, 0]
    args = (obs, x0, np.eye(6), a_sd, np.eye(idx.size) * 0.09, np.zeros((6, idx.size)))
    assert rtk.fix_epoch(*args, rtk.RtkConfig())[0].status == "fixed"
    ff = rtk.fix_epoch(*args, rtk.RtkConfig(max_fail_rate=1e-3))[0]
    assert ff.status == "failure rate" and ff.fail_rate > 0.1 and ff.ratio == np.inf
    with pytest.raises(ValueError, match="max_fail_rate"):
        rtk.RtkConfig(max_fail_rate=2.0)


def test_bootstrap_failure_rate():
    """Integer bootstrapping's failure rate against its definition: one ambiguity of sigma 0.1
    cycle fails when |e| > 0.5 (2 Phi(-5) = 5.7e-7); against Monte Carlo for a correlated pair."""
    from scipy.stats import norm
    assert rtk.bootstrap_failure_rate([0.01]) == pytest.approx(2 * norm.sf(5.0), rel=1e-9)
    Q = np.array([[0.09, 0.05], [0.05, 0.08]])
    res = rtk.lambda_search(np.zeros(2), Q)
    pf = rtk.bootstrap_failure_rate(res.d)
    g = np.random.default_rng(3)
    e = g.multivariate_normal(np.zeros(2), Q, 4000)
    wrong = np.mean([np.any(rtk.lambda_search(x, Q, candidates=1).best != 0) for x in e])
    assert wrong <= pf + 0.02 and pf < 0.5   # a bound on ILS's failure rate, and a sharp one
    assert pf - wrong < 0.1


# ---- robust weights per satellite ----------------------------------------------------------------

def _permuted(m, perm):
    """The same measurements with the satellites in another order."""
    from dataclasses import replace
    ch = {name: getattr(m, name)[:, perm] for name in
          ("pr_rover_m", "pr_base_m", "phase_rover_cyc", "phase_base_cyc", "lli_rover", "lli_base", "el_deg",
           "pos_sv_rover_ecef_m", "pos_sv_base_ecef_m", "truth_sd_ambiguity", "doppler_rover_hz", "snr_rover_dbhz")}
    ch.update({name: getattr(m, name)[perm] for name in ("sv", "system", "wavelength_m")})
    return replace(m, **ch)


def test_robust_weights_per_satellite():
    """A 5 cm phase error on one satellite: its weight falls, the clean satellites keep theirs, and
    the weights are the same whichever satellite is the reference."""
    from dataclasses import replace

    from course_lib import robust
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=5.0, canyon=False).rtk
    k, bad = 2, 3
    idx = np.flatnonzero(m.usable(15.0)[k])
    a = m.truth_sd_ambiguity[k, idx].copy()
    a[bad] += 0.05 / m.wavelength_m[idx[bad]]
    obs = rtk.dd_observation(m, k, idx, m.truth_pos_ecef_m[k], a, sigma_phase_m=0.003, sigma_pr_m=0.3,
                             use_code=False)
    h, _ = rtk.sd_ranges(m, k, idx, m.truth_pos_ecef_m[k])
    lam = m.wavelength_m[idx]
    e_sd = h + lam * a - lam * rtk.single_difference(m.phase_rover_cyc[k, idx], m.phase_base_cyc[k, idx])
    loss = robust.get("cauchy", 2.3849)
    weights = []
    for ref in (obs.ref, {int(m.system[idx[0]]): 1 if obs.ref[int(m.system[idx[0]])] != 1 else 2}):
        D, others = rtk.dd_operator(m.system[idx], {**obs.ref, **ref})
        o = replace(obs, D=D, others=others, r=D @ e_sd, R=rtk.dd_covariance(D, obs.sigma_sd_phase_m))
        weights.append(rtk.robust_sd_weights(o, loss)[1][0])
    np.testing.assert_allclose(weights[0], weights[1], atol=1e-9)
    w = weights[0]
    assert w[bad] < 0.3 and np.argmin(w) == bad and np.median(np.delete(w, bad)) > 0.8


@pytest.mark.parametrize("solver", [rtk.rtk_ekf, rtk.rtk_fgo])
def test_robust_solution_does_not_depend_on_satellite_order(solver):
    """The same 5 cm phase error on each satellite in turn: with that satellite first or last in the
    data, the robust (Cauchy) solution is the same to 1e-6 m."""
    from dataclasses import replace
    from course_lib.scenarios_rtk import rtk_scenario
    m = rtk_scenario(4, duration_s=12.0, canyon=False).rtk
    cfg = rtk.RtkConfig(loss="cauchy", loss_k=2.3849)
    S = m.n_sv
    for j in np.flatnonzero(m.usable(15.0).all(0))[:2]:
        mj = replace(m, phase_rover_cyc=m.phase_rover_cyc.copy())
        mj.phase_rover_cyc[6:10, j] += 0.05 / m.wavelength_m[j]
        first = solver(_permuted(mj, np.r_[j, np.delete(np.arange(S), j)]), cfg)
        last = solver(_permuted(mj, np.r_[np.delete(np.arange(S), j), j]), cfg)
        assert np.nanmax(np.abs(first.x_float[:, :3] - last.x_float[:, :3])) < 1e-6


# ---- the slip detector's rates ------------------------------------------------------------------

def test_slip_detector_rates_static_canyon():
    """Static receiver in the simulated canyon, 2 seeds x 60 s: at most 1 % false alarms on clean
    rows and at most 5 % missed slips (all of 1 to 10 cycles), phase minus integrated Doppler."""
    from course_lib.scenarios_rtk import rtk_scenario, slip_rates
    rates = []
    for seed in range(2):
        m = rtk_scenario(seed, duration_s=60.0, static=True).rtk
        rates.append(slip_rates(m, rtk.detect_cycle_slips(m), m.meta["truth_slips"]))
    assert sum(r["n_slips"] for r in rates) >= 5
    assert np.mean([r["false_alarm"] for r in rates]) <= 0.01
    assert np.mean([r["missed"] for r in rates]) <= 0.05


@pytest.mark.data
def test_slip_detector_on_the_real_baseline(baseline):
    """No false alarm on the clean real baseline; planted 5-cycle slips without LLI are found by the
    time-differenced SD phase test (no Doppler in these files) at least 3 times in 4."""
    from course_lib.scenarios_rtk import plant_slips, slip_rates
    clean = slip_rates(baseline, rtk.detect_cycle_slips(baseline), np.zeros((baseline.n_epochs, baseline.n_sv), bool))
    assert clean["false_alarm"] == 0.0
    m, where = plant_slips(baseline, 5, n=20, seed=5)
    r = slip_rates(m, rtk.detect_cycle_slips(m), where)
    assert r["n_slips"] == 20 and r["missed"] <= 0.25
