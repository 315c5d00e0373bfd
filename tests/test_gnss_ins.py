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
