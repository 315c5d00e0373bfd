"""course_lib.scenarios: reproducibility, physical plausibility, consistency of truth and measurements.

Build times are not asserted: benchmarks/scenarios_build.py prints them (600 to 10,000 epochs).
"""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from course_lib import geodesy, gnss, scenarios
from course_lib.scenarios import SkyView


@pytest.fixture(scope="module")
def canyon():
    return scenarios.urban_canyon()


@pytest.fixture(scope="module")
def sky():
    return scenarios.open_sky()


def _arrays(meas):
    return {f.name: getattr(meas, f.name) for f in fields(meas) if isinstance(getattr(meas, f.name), np.ndarray)}


def test_same_seed_same_scenario_other_seed_other_scenario(canyon):
    again = scenarios.urban_canyon()
    for name, v in _arrays(canyon.meas).items():
        np.testing.assert_array_equal(v, getattr(again.meas, name), err_msg=name)
    other = scenarios.urban_canyon(seed=7)
    assert not np.array_equal(canyon.trajectory.pos_enu_m, other.trajectory.pos_enu_m)


def test_a_longer_scenario_extends_a_shorter_one():
    short = scenarios.urban_canyon(duration_s=100.0)
    long = scenarios.urban_canyon(duration_s=300.0)
    np.testing.assert_allclose(long.trajectory.pos_enu_m[:100], short.trajectory.pos_enu_m, atol=1e-9)
    np.testing.assert_array_equal(long.sky.status[:100], short.sky.status)


# ---- trajectory -------------------------------------------------------------------------------------

def test_drive_is_the_same_path_at_any_rate():
    slow = scenarios.drive_trajectory(600.0, 1.0, seed=3)
    fast = scenarios.drive_trajectory(600.0, 100.0, seed=3)
    for name in ("pos_enu_m", "vel_enu_mps", "acc_enu_mps2", "att_rpy_rad", "omega_body_radps"):
        # Gauss-Legendre sums on the same knot grid: equal to rounding
        np.testing.assert_allclose(getattr(fast, name)[::100], getattr(slow, name), atol=1e-8, err_msg=name)


def test_drive_derivatives_are_consistent():
    tr = scenarios.drive_trajectory(600.0, 100.0, seed=4)
    dt = 0.01
    # central differences of the 100 Hz samples; error O(dt^2 * third derivative) < 1e-3
    v_fd = (tr.pos_enu_m[2:] - tr.pos_enu_m[:-2]) / (2 * dt)
    np.testing.assert_allclose(v_fd, tr.vel_enu_mps[1:-1], atol=1e-4)
    a_fd = (tr.vel_enu_mps[2:] - tr.vel_enu_mps[:-2]) / (2 * dt)
    # the jerk jumps where a ramp starts or ends: there the difference is off by O(dt * jump)
    np.testing.assert_allclose(a_fd, tr.acc_enu_mps2[1:-1], atol=5e-3)
    yaw = np.unwrap(tr.att_rpy_rad[:, 2])
    np.testing.assert_allclose((yaw[2:] - yaw[:-2]) / (2 * dt), tr.omega_body_radps[1:-1, 2], atol=1e-3)
    # body x forward: the velocity points along the yaw (yaw 0 = East, counter-clockwise)
    moving = tr.speed_mps > 0.5
    heading = np.arctan2(tr.vel_enu_mps[moving, 1], tr.vel_enu_mps[moving, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - tr.att_rpy_rad[moving, 2]))), 0.0, atol=1e-9)


def test_drive_is_an_urban_drive(canyon):
    tr = canyon.trajectory
    assert tr.speed_mps.max() <= 12.0 + 1e-9
    assert tr.speed_mps[0] == 0.0
    assert 2_000.0 < tr.dist_m[-1] < 10_000.0                     # a few km in 10 minutes
    turns = np.abs(np.diff(np.unwrap(tr.att_rpy_rad[:, 2]))).sum()
    assert turns > 3 * np.pi / 2                                    # at least three 90-degree turns
    np.testing.assert_allclose(tr.att_rpy_rad[:, :2], 0.0)          # level streets
    np.testing.assert_allclose(geodesy.ecef_to_enu(tr.pos_ecef_m, tr.origin_lla), tr.pos_enu_m, atol=1e-6)


def test_static_receiver():
    s = scenarios.static(duration_s=60.0)
    np.testing.assert_allclose(s.trajectory.pos_enu_m, 0.0)
    np.testing.assert_allclose(s.meas.truth_vel_ecef_mps, 0.0)
    assert s.trajectory_at(10.0).n == 600


# ---- constellation ---------------------------------------------------------------------------------

def test_orbits_have_realistic_radius_and_period():
    const = scenarios.default_constellation()
    t = np.array([0.0, 43_082.0, 86_164.09])   # half and one sidereal day
    pos, vel = const.state_ecef(t)
    r = np.linalg.norm(pos, axis=-1)
    gps, geo = const.sv.astype(str) == "G01", const.kind == "GEO"
    assert r[0, gps][0] == pytest.approx(26_559_700.0)
    np.testing.assert_allclose(r[:, geo], 42_164_170.0, rtol=1e-5)
    # GPS: two orbits per sidereal day (to 0.02 %); GEO stays put in ECEF
    period = 2 * np.pi / const.n_radps[gps][0]
    assert period == pytest.approx(86_164.09 / 2, rel=2e-4)
    np.testing.assert_allclose(pos[:, geo], pos[:1, geo].repeat(3, 0), atol=1e-3)
    np.testing.assert_allclose(vel[:, geo], 0.0, atol=1e-9)
    # inertial speed of a GPS satellite: sqrt(mu / a) = 3.87 km/s
    v_eci = vel[0, gps] + np.cross([0, 0, gnss.OMEGA_E_RADPS], pos[0, gps])
    assert np.linalg.norm(v_eci) == pytest.approx(3873.8, rel=1e-3)


def test_satellite_velocity_is_the_derivative_of_position():
    const = scenarios.default_constellation(t0_s=1234.0)
    h = 0.5
    t = np.array([100.0 - h, 100.0, 100.0 + h])
    pos, vel = const.state_ecef(t)
    np.testing.assert_allclose((pos[2] - pos[0]) / (2 * h), vel[1], atol=1e-3)


def test_sky_from_hong_kong(sky):
    n_vis = (sky.sky.status != SkyView.BELOW_MASK).sum(axis=1)
    assert n_vis.min() >= 15                 # GPS + BeiDou above 10 degrees from 22 N: about 20-30
    geo = np.isin(sky.sky.sv, ["C01", "C02", "C03", "C04", "C05"])
    assert np.all(sky.sky.status[:, geo] == SkyView.LOS)   # the GEO satellites hang over Asia
    # the stored elevation and azimuth are those of the true receiver
    m = sky.meas
    el, az = geodesy.elevation_azimuth(m.truth_pos_ecef_m[m.epoch], m.pos_sv_ecef_m)
    np.testing.assert_allclose(el, m.el_deg, atol=1e-9)


# ---- measurements ----------------------------------------------------------------------------------

def test_pseudoranges_follow_the_model_with_the_recorded_errors(canyon):
    m = canyon.meas
    r, _, _ = gnss.geometric_range(m.truth_pos_ecef_m[m.epoch], m.pos_sv_ecef_m)
    b = m.truth_clock_bias_m[m.epoch, np.searchsorted(m.systems, m.system)]
    # the truth uses the exact Earth rotation during the flight; the model's Sagnac term is
    # first order in omega_e tau: the two agree to the millimetre
    np.testing.assert_allclose(m.pr_m - b - m.truth_pr_error_m, r, atol=2e-3)


def test_error_sizes(canyon, sky):
    m = sky.meas
    z = m.truth_pr_error_m / m.sigma_pr_m
    assert abs(z.mean()) < 0.1 and 0.9 < z.std() < 1.1          # LOS errors have exactly sigma_pr_m
    c = canyon.meas
    nlos = c.truth_nlos
    assert 0.1 < nlos.mean() < 0.6
    assert np.all(c.truth_pr_error_m[nlos] > c.truth_pr_error_m[nlos].min() - 1)  # finite
    assert np.median(c.truth_pr_error_m[nlos]) > 10.0             # tens of metres
    assert np.percentile(c.truth_pr_error_m[nlos], 90) < 100.0
    # NLOS is correlated in time: a satellite that is NLOS now is NLOS a second later far more
    # often than the NLOS share (buildings come and go every ~3 s at 10 m/s), and while it stays
    # NLOS its error is strongly correlated from one epoch to the next (same street, same reflector)
    st = canyon.sky.status
    now, nxt = st[:-1] == SkyView.NLOS, st[1:] == SkyView.NLOS
    assert (now & nxt).sum() / now.sum() > 0.55
    col = {name: j for j, name in enumerate(canyon.sky.sv)}
    E = np.full(st.shape, np.nan)
    E[c.epoch[nlos], [col[v] for v in c.sv[nlos]]] = c.truth_pr_error_m[nlos]
    pair = np.isfinite(E[1:]) & np.isfinite(E[:-1])
    assert np.corrcoef(E[1:][pair], E[:-1][pair])[0, 1] > 0.7
    # buildings: fewer satellites than in open sky along the same drive
    assert c.satellites_per_epoch().mean() < 0.8 * m.satellites_per_epoch().mean()


def test_doppler_is_consistent_with_the_truth(canyon):
    m = canyon.meas
    rate, _, _ = gnss.pseudorange_rate(m.truth_pos_ecef_m[m.epoch], m.truth_vel_ecef_mps[m.epoch],
                                       m.truth_clock_drift_mps[m.epoch], m.pos_sv_ecef_m, m.vel_sv_ecef_mps)
    z = (m.prr_mps - rate) / m.sigma_prr_mps
    assert abs(z.mean()) < 0.05 and 0.95 < z.std() < 1.05


def test_clock_bias_follows_the_drift(canyon):
    m = canyon.meas
    db = np.diff(m.truth_clock_bias_m[:, 0])
    mid = 0.5 * (m.truth_clock_drift_mps[1:] + m.truth_clock_drift_mps[:-1])
    assert np.std(db - mid) < 0.2                 # bias white-frequency noise of 0.05 m per sqrt(s)
    isb = m.truth_clock_bias_m[:, 1] - m.truth_clock_bias_m[:, 0]
    np.testing.assert_allclose(isb, isb[0])


def test_one_constellation():
    s = scenarios.open_sky(duration_s=20.0, systems=(gnss.GPS,))
    assert list(s.meas.systems) == [gnss.GPS]
    assert s.meas.truth_clock_bias_m.shape == (20, 1)
    assert np.all(np.char.startswith(s.meas.sv, "G"))


def test_error_story_of_the_default_scenario(canyon, sky):
    # per-epoch WLS suffers from NLOS in the canyon (order 10-20 m), not in open sky (about 1 m)
    e = gnss.error_stats(gnss.horizontal_errors_m(gnss.wls(canyon.meas).pos_ecef_m, canyon.meas.truth_pos_ecef_m))
    e_sky = gnss.error_stats(gnss.horizontal_errors_m(gnss.wls(sky.meas).pos_ecef_m, sky.meas.truth_pos_ecef_m))
    print(f"WLS horizontal error: canyon {e}, open sky {e_sky}")
    assert 8.0 < e["mean_m"] < 25.0 and e["max_m"] > 3 * e["mean_m"]
    assert e_sky["mean_m"] < 2.0


def test_imu_hook():
    ins = pytest.importorskip("course_lib.ins")
    s = scenarios.urban_canyon(duration_s=20.0)
    imu = s.imu_stream(ins.Imu.ideal(), rate_hz=100.0)
    assert imu.t_s.shape == (2000,)
    np.testing.assert_allclose(s.trajectory_at(100.0).pos_enu_m[::100], s.trajectory.pos_enu_m, atol=1e-8)


@pytest.mark.parametrize("kwargs, match", [
    (dict(duration_s=-5.0), "duration_s must be a positive"),
    (dict(rate_hz=0.0), "rate_hz must be a positive"),
    (dict(trajectory="flight"), "trajectory must be 'drive' or 'static'"),
    (dict(systems=(3,)), "systems must be a non-empty subset"),
    (dict(elevation_mask=5.0), "elevation_mask"),
])
def test_bad_configuration(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        scenarios.build(1, **kwargs)


def test_sky_view_and_measurement_rows_agree(canyon):
    m, S = canyon.meas, canyon.sky
    tracked = np.isin(S.status, (SkyView.LOS, SkyView.NLOS))
    np.testing.assert_array_equal(tracked.sum(axis=1), m.satellites_per_epoch())
    assert np.all(m.el_deg >= canyon.config.elevation_mask_deg)
    col = {name: j for j, name in enumerate(S.sv)}
    status_of_row = S.status[m.epoch, [col[v] for v in m.sv]]
    np.testing.assert_array_equal(status_of_row == SkyView.NLOS, m.truth_nlos)
    assert m.cn0_dbhz.min() >= canyon.config.cn0_min_dbhz
