"""course_lib.gnss_ins: loosely coupled GNSS/INS, open and closed loop, on course_lib.kalman."""
from __future__ import annotations

import numpy as np
import pytest

from course_lib import gnss, gnss_ins, ins, kalman, scenarios

OUTAGE = (300.0, 330.0)


def _truth_fixes(traj, sigma_pos_m, sigma_vel_mps, rng=None):
    n = traj.t_s.shape[0]
    pos, vel = traj.pos_enu_m.copy(), traj.vel_enu_mps.copy()
    if rng is not None:
        pos += rng.normal(0, sigma_pos_m, pos.shape)
        vel += rng.normal(0, sigma_vel_mps, vel.shape)
    return gnss_ins.GnssFixes(traj.t_s.copy(), pos, np.tile(np.eye(3) * sigma_pos_m ** 2, (n, 1, 1)), traj.origin_lla,
                              vel, np.tile(np.eye(3) * sigma_vel_mps ** 2, (n, 1, 1)))


@pytest.fixture(scope="module")
def drive():
    sc = scenarios.open_sky(seed=7, duration_s=120.0)
    return sc, sc.trajectory_at(100.0)


def test_huge_R_closed_loop_is_the_free_ins(drive):
    """A KF whose measurements carry no information is pure prediction: the INS alone (reference:
    ins.mechanize on the same stream), and the open loop's [p, v] equals the free INS too."""
    sc, tr100 = drive
    imu = ins.Imu.consumer_mems()
    m = ins.simulate_imu(tr100, imu, np.random.default_rng(1))
    init = ins.initial_state_from(sc.trajectory)
    fixes = _truth_fixes(sc.trajectory, 1e10, 1e10)
    free = ins.mechanize(m, init)
    k = np.searchsorted(m.t_s, sc.trajectory.t_s)
    closed = gnss_ins.closed_loop(m, fixes, init, imu)
    assert np.abs(closed.pos_enu_m - free.pos_enu_m[k]).max() < 1e-6 * max(1.0, np.abs(free.pos_enu_m).max())
    assert np.abs(closed.b_accel_mps2).max() < 1e-9
    opened = gnss_ins.open_loop(m, fixes, init)
    assert np.abs(opened.pos_enu_m - free.pos_enu_m[k]).max() < 1e-6 * max(1.0, np.abs(free.pos_enu_m).max())
    assert np.abs(opened.vel_enu_mps - free.vel_enu_mps[k]).max() < 1e-8 * max(1.0, np.abs(free.vel_enu_mps).max())


def test_closed_loop_estimates_biases_within_its_covariance(drive):
    """Constant biases, good fixes: the estimated biases and attitude lie within 3 sigma of P."""
    sc, tr100 = drive
    imu = ins.Imu.consumer_mems()
    errors = ins.ImuErrors(b_accel_mps2=[0.03, -0.02, 0.05], b_gyro_radps=np.radians([0.05, -0.08, 0.1]))
    m = ins.simulate_imu(tr100, imu, np.random.default_rng(2), errors=errors)
    fixes = _truth_fixes(sc.trajectory, 0.5, 0.05, np.random.default_rng(3))
    r = gnss_ins.closed_loop(m, fixes, ins.initial_state_from(sc.trajectory), imu)
    sig = np.sqrt(np.diagonal(r.P[-1]))
    err_bg = r.b_gyro_radps[-1] - m.bias_gyro_radps[-1]
    err_ba = r.b_accel_mps2[-1] - m.bias_accel_mps2[-1]
    assert np.all(np.abs(err_bg) < 3 * sig[12:15]), (err_bg, sig[12:15])
    assert np.all(np.abs(err_ba) < 3 * sig[9:12]), (err_ba, sig[9:12])
    # the observable ones are actually learned: vertical accel bias and the gyro biases
    assert abs(err_ba[2]) < 0.005 and np.all(np.abs(err_bg) < np.radians(0.01))
    att_err = np.angle(np.exp(1j * (r.att_rpy_rad[-1] - sc.trajectory.att_rpy_rad[-1])))
    assert np.all(np.abs(att_err) < 3 * sig[6:9] + 1e-4)
    assert r.updated.all()


def _outage_errors(sc, imu=None):
    imu = imu or ins.Imu.consumer_mems()
    traj = sc.trajectory
    m = sc.imu_stream(imu)
    fixes = gnss_ins.gnss_fixes(sc.meas, traj.origin_lla, outage=OUTAGE)
    init = ins.NavState(fixes.pos_enu_m[0], traj.vel_enu_mps[0], traj.att_rpy_rad[0] + np.radians([0.5, 0.5, 2.0]))
    mask = gnss_ins.in_outage(traj.t_s, OUTAGE)
    truth = sc.meas.truth_pos_ecef_m
    out = {}
    for name, res in (("closed", gnss_ins.closed_loop(m, fixes, init, imu)), ("open", gnss_ins.open_loop(m, fixes, init))):
        out[name] = gnss.horizontal_errors_m(res.pos_ecef_m, truth)
    out["gnss_ekf"] = gnss.horizontal_errors_m(kalman.gnss_ekf(gnss_ins.with_outage(sc.meas, OUTAGE)).pos_ecef_m, truth)
    # WLS has no fix in the outage: hold the last one
    held = gnss.wls(sc.meas).pos_ecef_m.copy()
    held[mask] = np.nan
    for k in range(1, held.shape[0]):
        if not np.all(np.isfinite(held[k])):
            held[k] = held[k - 1]
    out["wls_hold"] = gnss.horizontal_errors_m(held, truth)
    return {k: (float(np.nanmean(v[mask])), float(np.nanmean(v))) for k, v in out.items()}


def test_closed_loop_bridges_a_30_s_outage_on_the_default_scenario():
    e = _outage_errors(scenarios.urban_canyon())
    print("mean horizontal error [m] (outage 300-330 s, whole run):",
          {k: (round(a, 2), round(b, 2)) for k, (a, b) in e.items()})
    assert e["closed"][0] < e["open"][0]
    assert e["closed"][0] < e["gnss_ekf"][0]
    assert e["closed"][0] < e["wls_hold"][0]
    assert e["closed"][1] < e["open"][1]        # better over the whole run too


def test_closed_loop_wins_the_outage_on_most_seeds():
    wins = []
    for seed in (1, 2, 3, 4):
        e = _outage_errors(scenarios.urban_canyon(seed=seed, duration_s=360.0))
        print(seed, {k: round(a, 2) for k, (a, _) in e.items()})
        wins.append(e["closed"][0] < min(e["open"][0], e["gnss_ekf"][0], e["wls_hold"][0]))
    assert sum(wins) >= 3, wins


def test_bad_inputs(drive):
    sc, tr100 = drive
    imu = ins.Imu.ideal()
    m = ins.simulate_imu(tr100, imu, None, errors=ins.ImuErrors())
    fixes = _truth_fixes(sc.trajectory, 1.0, 0.1)
    init = ins.initial_state_from(sc.trajectory)
    shifted = gnss_ins.GnssFixes(fixes.t_s + 0.005, fixes.pos_enu_m, fixes.Sigma_enu_m2, fixes.origin_lla)
    with pytest.raises(ValueError, match="has no IMU sample at the same time"):
        gnss_ins.closed_loop(m, shifted, init, imu)
    with pytest.raises(TypeError, match="ImuMeasurements"):
        gnss_ins.open_loop(sc.trajectory, fixes, init)
    with pytest.raises(TypeError, match="GnssFixes"):
        gnss_ins.open_loop(m, sc.meas, init)
    with pytest.raises(ValueError, match="end > start"):
        gnss_ins.in_outage(fixes.t_s, (30.0, 10.0))
    with pytest.raises(ValueError, match="covariance must be"):
        gnss_ins.gnss_fixes(sc.meas, sc.trajectory.origin_lla, covariance="magic")


def _few_satellites(meas, window, keep):
    """A copy with only `keep` satellites per epoch inside window (start_s, end_s): the others NaN."""
    out = meas.copy()
    inside = gnss_ins.in_outage(meas.t_s, window)
    for j in np.flatnonzero(inside):
        rows = np.flatnonzero((meas.epoch == j) & np.isfinite(meas.pr_m))
        gps = rows[meas.system[rows] == 0]
        kept = gps[np.argsort(-meas.el_deg[gps])][:keep]           # the highest GPS satellites
        drop = np.setdiff1d(rows, kept)
        out.pr_m[drop] = np.nan
        out.prr_mps[drop] = np.nan
    return out


@pytest.mark.parametrize("keep", [2, 3])
def test_tightly_coupled_updates_with_too_few_satellites_for_a_fix_and_beats_loose(keep):
    """Between 60 and 100 s only `keep` satellites are tracked: WLS has no fix, so the loosely coupled
    closed loop coasts on its INS; the tightly coupled filter still updates with every pseudorange."""
    sc = scenarios.open_sky(seed=11, duration_s=150.0)
    imu = ins.Imu.consumer_mems()
    m = sc.imu_stream(imu)
    window = (60.0, 100.0)
    few = _few_satellites(sc.meas, window, keep)
    init = ins.initial_state_from(sc.trajectory)
    fixes = gnss_ins.gnss_fixes(few, sc.trajectory.origin_lla)
    inside = gnss_ins.in_outage(sc.meas.t_s, window)
    assert not fixes.available[inside].any()                     # no fix for the loosely coupled filter
    loose = gnss_ins.closed_loop(m, fixes, init, imu)
    tight = gnss_ins.tightly_coupled(m, few, init, imu)
    assert tight.updated[inside].all()
    truth = sc.meas.truth_pos_ecef_m
    e_loose = gnss.horizontal_errors_m(loose.pos_ecef_m, truth)[inside]
    e_tight = gnss.horizontal_errors_m(tight.pos_ecef_m, truth)[inside]
    # measured (seed 11): 2 GPS satellites, mean 3.2 m against 26.9 m, max 11.9 m against 92.9 m
    assert e_tight.max() < 0.5 * e_loose.max(), (e_tight.max(), e_loose.max())
    assert e_tight.mean() < 0.5 * e_loose.mean(), (e_tight.mean(), e_loose.mean())
    # the slide's residual metric (mean absolute pseudorange residual per epoch) exists at every epoch
    assert np.all(np.isfinite(tight.config["mean_abs_pr_residual_m"]))


def test_error_state_matrix_matches_finite_differences_of_the_mechanization():
    """Perturb each of the 15 error states of a flat-Earth INS, mechanize 0.2 s, and compare the error
    that comes out with expm(F dt) of gnss_ins.error_state_matrix (reference: the mechanization itself)."""
    from scipy.linalg import expm

    rate, dt = 100.0, 0.2
    t = np.arange(0.0, dt + 1e-9, 1.0 / rate)
    f = np.tile([0.8, -0.3, 9.9], (t.size, 1))
    w = np.tile([0.02, -0.01, 0.05], (t.size, 1))
    s0 = ins.NavState([10.0, -5.0, 2.0], [8.0, 3.0, 0.1], np.radians([3.0, -2.0, 40.0]))
    g = 9.8

    def run(dx):
        q = ins.quat_multiply(ins.quat_from_rotvec(dx[6:9]), s0.quat)    # R_hat = exp([dpsi]x) R
        s = ins.NavState(s0.pos_enu_m + dx[0:3], s0.vel_enu_mps + dx[3:6], ins.rpy_from_quat(q), q)
        return ins.propagate(s, t, f - dx[9:12], w - dx[12:15], earth="flat", g_mps2=g)

    ref = run(np.zeros(15))
    eps = np.r_[[1e-3] * 3, [1e-3] * 3, [1e-6] * 3, [1e-5] * 3, [1e-7] * 3]
    Phi_fd = np.zeros((15, 15))
    for i in range(15):
        d = np.zeros(15)
        d[i] = eps[i]
        out = run(d)
        dpsi = ins.quat_multiply(out.quat, ref.quat * [1, -1, -1, -1])   # R_hat R^T as a quaternion
        err = np.r_[out.pos_enu_m - ref.pos_enu_m, out.vel_enu_mps - ref.vel_enu_mps, 2 * dpsi[1:4], d[9:15]]
        Phi_fd[:, i] = err / eps[i]
    R_mid = ins.quat_to_R(ref.quat)           # the attitude barely turns in 0.2 s: the mean is enough here
    R_hat = 0.5 * (s0.R + R_mid)
    F = gnss_ins.error_state_matrix(R_hat, R_hat @ f[0])
    Phi = expm(F * dt)
    # first-order model: the neglected terms are O(w dt) relative (w dt = 0.01) and the curvature of exp
    np.testing.assert_allclose(Phi_fd, Phi, rtol=0, atol=2e-3 * np.abs(Phi).max())
    # the couplings the filter lives on: tilt -> velocity (g dt) and gyro bias -> attitude (-R dt)
    np.testing.assert_allclose(Phi_fd[3:6, 6:9], Phi[3:6, 6:9], rtol=0.02, atol=1e-3)
    np.testing.assert_allclose(Phi_fd[6:9, 12:15], Phi[6:9, 12:15], rtol=0.02, atol=1e-4)


def test_tightly_coupled_robust_options_resist_pseudorange_outliers():
    """Three satellites' pseudoranges carry +60 m (a reflected signal) between 20 and 35 s: the TC EKF
    with Huber or Cauchy (the factor graph's loss objects) or a 99.9 % gate keeps its position error
    below half of the plain least-squares update's, and reports the settings it ran with."""
    sc = scenarios.open_sky(seed=11, duration_s=40.0)
    imu = ins.Imu.consumer_mems()
    m = sc.imu_stream(imu)
    init = ins.initial_state_from(sc.trajectory)
    bad = sc.meas.copy()
    window = (20.0, 35.0)
    inside = gnss_ins.in_outage(bad.t_s, window)
    svs = np.unique(bad.sv[np.isfinite(bad.pr_m)])[:3]
    rows = inside[bad.epoch] & np.isin(bad.sv, svs)
    bad.pr_m[rows] += 60.0
    truth = sc.meas.truth_pos_ecef_m
    err = {}
    for name, kw in [("l2", {}), ("huber", dict(loss="huber")), ("cauchy", dict(loss="cauchy")),
                     ("gate", dict(gate_probability=0.999))]:
        res = gnss_ins.tightly_coupled(m, bad, init, imu, **kw)
        err[name] = gnss.horizontal_errors_m(res.pos_ecef_m, truth)[inside].max()
        assert res.config["loss"] == kw.get("loss") and res.config["gate_probability"] == kw.get("gate_probability")
    for name in ("huber", "cauchy", "gate"):
        assert err[name] < 0.5 * err["l2"], err
