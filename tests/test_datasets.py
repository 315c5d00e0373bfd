"""course_lib.datasets: ephemeris, atmosphere, weighting, clock jumps, readers and bad inputs.

References:
- satellite states: the SvPosition*/SvVelocity*/SvClockBias columns that Google computed for the
  GSDC smartphone logs, recomputed here from the matching IGS broadcast files (gnss_lib_py data);
- Klobuchar and Saastamoinen: the unit-test values of RTKLIB 2.4.3 (test/utest/t_atmos.c,
  utest1 for ionmodel() with the IS-GPS-200 algorithm, utest3 for tropmodel());
- BeiDou (incl. GEO) orbits: the measured pseudoranges of the TST recording at the surveyed
  ground-truth positions (no independent BeiDou ephemeris computation is in the data).
"""
from __future__ import annotations

import shutil
from datetime import datetime

import numpy as np
import pytest

from datapaths import require_data
from course_lib import datasets as ds
from course_lib import gnss
from course_lib.gnss import BDS, C_MPS, GPS

GLP = ("real", "gnss_lib_py")
TST = ds.URBAN_CANYON_DIR


# ---- broadcast ephemeris vs Google's satellite states ----------------------------------------------

def _gsdc_gps_l1(path):
    cols = ds.read_csv_columns(path, "GSDC")
    num = lambda c: ds.csv_column(cols, c, path)
    if "ConstellationType" in cols:  # device_gnss.csv (2022)
        g = np.array([c == "1" and s == "GPS_L1" for c, s in zip(cols["ConstellationType"], cols["SignalType"])])
        t_sv = num("ReceivedSvTimeNanosSinceGpsEpoch") * 1e-9
        names = [("SvPositionXEcefMeters", "SvPositionYEcefMeters", "SvPositionZEcefMeters"),
                 ("SvVelocityXEcefMetersPerSecond", "SvVelocityYEcefMetersPerSecond", "SvVelocityZEcefMetersPerSecond"),
                 "SvClockBiasMeters", "Svid"]
    else:  # _derived.csv (2021)
        g = np.array([c == "1" and s == "GPS_L1" for c, s in zip(cols["constellationType"], cols["signalType"])])
        t_sv = num("receivedSvTimeInGpsNanos") * 1e-9
        names = [("xSatPosM", "ySatPosM", "zSatPosM"), ("xSatVelMps", "ySatVelMps", "zSatVelMps"),
                 "satClkBiasM", "svid"]
    pos = np.stack([num(c) for c in names[0]], axis=1)[g]
    vel = np.stack([num(c) for c in names[1]], axis=1)[g]
    sv = np.array([f"G{int(s):02d}" for s in num(names[3])[g]])
    return sv, t_sv[g], pos, vel, num(names[2])[g]


@pytest.mark.parametrize("log, nav", [
    (("google_decimeter_2022", "device_gnss.csv"), "brdc1190.21n"),
    (("google_decimeter_2021", "Pixel4_derived_clkdiscnt.csv"), "brdc1180.21n"),
])
@pytest.mark.data
def test_gps_satellite_states_match_gsdc(log, nav):
    """Position and clock at transmit time agree with Google's to < 5 cm (issue target: 1 m).

    ReceivedSvTime is the satellite-clock reading at transmission; transmit_time() with P = 0
    turns it into GPS time (t = t_sv - dt_sv), where Google evaluates the orbit. Measured: 3 mm
    position, < 1 mm clock, < 1 mm/s velocity; without the dt_sv step the position is 1.6-1.9 m
    off, so a 5 cm tolerance tests that step too."""
    sv, t_sv, pos_ref, vel_ref, clk_ref_m = _gsdc_gps_l1(require_data(*GLP, *log))
    eph = ds.BroadcastEphemeris.from_rinex(require_data(*GLP, "rinex_nav", nav))
    t_tx, rec = ds.transmit_time(eph, sv, t_sv, np.zeros(sv.size))
    assert np.all(rec >= 0)
    pos, vel, clk_s, _ = ds.satellite_states(eph, sv, t_tx, rec=rec)
    assert np.max(np.linalg.norm(pos - pos_ref, axis=1)) < 0.05
    assert np.max(np.abs(clk_s * C_MPS - clk_ref_m)) < 0.05
    assert np.max(np.linalg.norm(vel - vel_ref, axis=1)) < 0.01
    pos_sv_time, *_ = ds.satellite_states(eph, sv, t_sv, rec=rec)  # the skipped dt_sv step shows
    assert np.max(np.linalg.norm(pos_sv_time - pos_ref, axis=1)) > 0.5


@pytest.fixture(scope="module")
def tst():
    require_data(*TST)
    return ds.load_urban_canyon(require_data())


def _residuals_at_truth(meas):
    """Pseudorange residual at the true position, with each epoch's per-system median removed
    (it holds the receiver clock bias)."""
    res = np.full(meas.n_rows, np.nan)
    for k, sl in enumerate(meas.epoch_slices()):
        n = sl.stop - sl.start
        rho, _ = gnss.pseudorange(np.broadcast_to(meas.truth_pos_ecef_m[k], (n, 3)), np.zeros(n), meas.pos_sv_ecef_m[sl])
        d = meas.pr_m[sl] - rho
        for s in np.unique(meas.system[sl]):
            m = meas.system[sl] == s
            d[m] -= np.median(d[m])
        res[sl] = d
    return res


@pytest.mark.data
def test_beidou_orbits_fit_measured_pseudoranges(tst):
    """With the surveyed positions, strong high satellites leave metre-level residuals for GPS,
    BeiDou MEO/IGSO and BeiDou GEO alike (a GEO orbit without its -5 deg / omega_e t_k rotation
    is kilometres off). Median |residual| < 3 m for C/N0 >= 40 dB-Hz above 40 deg (measured:
    about 1 m; multipath in the canyon sets the scale)."""
    res = _residuals_at_truth(tst)
    strong = (tst.cn0_dbhz >= 40) & (tst.el_deg >= 40)
    prn = np.array([int(s[1:]) for s in tst.sv])
    geo = (tst.system == BDS) & np.isin(prn, list(ds.GEO_PRNS))
    for name, sel in (("GPS", tst.system == GPS), ("BDS non-GEO", (tst.system == BDS) & ~geo), ("BDS GEO", geo)):
        rows = sel & strong
        assert rows.sum() > 100, name
        assert np.median(np.abs(res[rows])) < 3.0, name


@pytest.mark.data
def test_geo_satellites_stay_put(tst):
    """A GEO satellite is nearly fixed in ECEF: radius about 42,164 km, speed below 150 m/s
    (the north-south swing of an orbit inclined by i is 3.07 km/s sin i: 73 m/s measured, i about
    1.4 deg), while the GPS satellites move at about 3 km/s (as would a GEO orbit evaluated
    without its rotation)."""
    prn = np.array([int(s[1:]) for s in tst.sv])
    geo = (tst.system == BDS) & np.isin(prn, list(ds.GEO_PRNS))
    r = np.linalg.norm(tst.pos_sv_ecef_m[geo], axis=1)
    assert np.all(np.abs(r - 42_164e3) < 200e3)
    assert np.max(np.linalg.norm(tst.vel_sv_ecef_mps[geo], axis=1)) < 150.0
    meo = (tst.system == GPS)
    assert np.min(np.linalg.norm(tst.vel_sv_ecef_mps[meo], axis=1)) > 2_000.0


# ---- atmosphere: RTKLIB unit-test values ----------------------------------------------------------

def _gps_seconds(*ymdhms):
    return (datetime(*ymdhms) - datetime(1980, 1, 6)).total_seconds()


ION = ([0.2e-7, -0.8e-8, -0.5e-7, 0.1e-6], [0.2e6, 0.2e6, -0.1e6, -0.1e7])


@pytest.mark.parametrize("t, lat, lon, az, el, expected", [
    ((2007, 1, 16, 1), 35, 140, 60, 75, 6.73590532099438),
    ((2007, 1, 16, 1), -80, -170, 60, 75, 3.56895382197387),
    ((2007, 1, 16, 1), 10, 30, 60, 75, 3.80716435655161),
    ((2007, 1, 16, 13), 35, 140, 60, 75, 5.21796954585452),
    ((2007, 1, 16, 22), 35, 140, 60, 75, 5.90190539264777),
    ((2007, 1, 16, 1), 35, 140, 190, 3, 21.6345415123632),
    ((2007, 1, 16, 1), 35, 140, 350, 60, 7.33844278822561),
    ((2007, 1, 16, 1), 35, 140, 0, 90, 6.58339711400694),
])
def test_klobuchar_rtklib_reference(t, lat, lon, az, el, expected):
    """RTKLIB t_atmos.c utest1 (ionmodel, tolerance 1e-8 m there; 1e-6 m here for the
    different order of floating-point operations)."""
    got = ds.klobuchar_delay_m(_gps_seconds(*t), lat, lon, el, az, *ION)
    assert abs(float(got) - expected) < 1e-6


@pytest.mark.parametrize("lat, h, el, humi, expected", [
    (35, 100.0, 75, 0.5, 2.44799870144088),
    (35, 100.0, 3, 0.5, 45.1808916506163),
    (-80, 1000.0, 75, 0.5, 2.17295817298152),
    (35, 100.0, -10, 0.0, 0.0),        # below the horizon
    (-80, 100000.0, 75, 0.0, 0.0),     # above the model's 10 km
    (-80, -200.0, 75, 0.0, 0.0),       # below -100 m
])
def test_saastamoinen_rtklib_reference(lat, h, el, humi, expected):
    """RTKLIB t_atmos.c utest3 (tropmodel with relative humidity 0.5 or 0)."""
    assert abs(float(ds.saastamoinen_delay_m(lat, h, el, humi)) - expected) < 1e-6


@pytest.mark.parametrize("el, extra_lo, extra_hi", [(15.0, 0.12, 0.14), (10.0, 0.40, 0.46), (5.0, 2.9, 3.2)])
def test_troposphere_mapping_one_over_sin_against_black_eisner(el, extra_lo, extra_hi):
    """The default mapping 1/sin(el) (RTKLIB's 1/cos z) ignores the Earth's curvature: against
    Black & Eisner's m = 1.001/sqrt(0.002001 + sin^2 el) (RTCA DO-229) it adds 0.13 m at 15 deg,
    0.43 m at 10 deg and 3.05 m at 5 deg on the 2.43 m zenith delay of Hong Kong at sea level;
    both agree at the zenith (to 1e-5 m)."""
    one_over_sin = float(ds.saastamoinen_delay_m(22.3, 0.0, el, 0.7))
    be = float(ds.saastamoinen_delay_m(22.3, 0.0, el, 0.7, mapping="black_eisner"))
    zenith = float(ds.saastamoinen_delay_m(22.3, 0.0, 90.0, 0.7))
    s = np.sin(np.radians(el))
    assert one_over_sin == pytest.approx(zenith / s, rel=1e-12)
    assert be == pytest.approx(zenith * 1.001 / np.sqrt(0.002001 + s * s), rel=1e-12)
    assert extra_lo < one_over_sin - be < extra_hi
    assert float(ds.saastamoinen_delay_m(22.3, 0.0, 90.0, 0.7, mapping="black_eisner")) == pytest.approx(zenith, abs=1e-5)
    with pytest.raises(ValueError, match="mapping must be one of"):
        ds.saastamoinen_delay_m(22.3, 0.0, el, 0.7, mapping="niell")


def test_klobuchar_scales_to_b1i_and_bad_coefficients():
    i_l1 = ds.klobuchar_delay_m(_gps_seconds(2007, 1, 16, 1), 35, 140, 75, 60, *ION)
    ratio = (ds.FREQ_HZ[GPS] / ds.FREQ_HZ[BDS]) ** 2  # the B1I delay is 1.84 % larger
    assert ratio == pytest.approx(1.0184, abs=1e-4) and i_l1 > 0
    with pytest.raises(ValueError, match="4 coefficients"):
        ds.klobuchar_delay_m(0.0, 35, 140, 75, 60, [1e-8, 0, 0], ION[1])


def test_gogps_sigma_definition():
    """sigma0 at zenith and 50 dB-Hz; 1/sin(el) at 50 dB-Hz; sqrt(A) = sqrt(30) at S = F = 10 dB-Hz
    and zenith (A is defined as the variance factor there); larger for weaker, lower signals."""
    assert ds.gogps_sigma(90.0, 50.0) == pytest.approx(1.0)
    assert ds.gogps_sigma(30.0, 50.0, sigma0=2.0) == pytest.approx(4.0)
    assert ds.gogps_sigma(90.0, 10.0) == pytest.approx(np.sqrt(30.0))
    s = ds.gogps_sigma(np.array([60.0, 45.0, 45.0, 20.0]), np.array([45.0, 45.0, 30.0, 30.0]))
    assert np.all(np.diff(s) > 0)


# ---- receiver clock jumps --------------------------------------------------------------------------

def test_detect_clock_jumps_synthetic():
    """Pseudoranges drifting at 64 m/s with +2 ms at epoch 3 and -1 ms at epoch 6: found exactly,
    also when one satellite lacks Doppler."""
    n_ep, n_sv = 9, 5
    rng = np.random.default_rng(3)
    epoch = np.repeat(np.arange(n_ep), n_sv)
    sv = np.tile([f"G{i:02d}" for i in range(1, n_sv + 1)], n_ep)
    rate = np.tile(rng.uniform(-800, 800, n_sv), n_ep) + 64.0
    t = np.arange(n_ep, dtype=float)
    jump = np.zeros(n_ep)
    jump[3], jump[6] = 2, -1
    pr = 2.2e7 + rate * t[epoch] + np.cumsum(jump)[epoch] * ds.MS_M + rng.normal(0, 3, epoch.size)
    prr = rate + rng.normal(0, 0.1, epoch.size)
    prr[sv == "G02"] = np.nan
    assert list(ds.detect_clock_jumps(epoch, sv, pr, prr, t)) == list(jump.astype(int))


@pytest.mark.data
def test_tst_clock_jumps_repaired(tst):
    """The TST receiver steers its clock by whole milliseconds; after the repair the WLS clock
    bias runs continuously at about 64 m/s (epoch-to-epoch steps far below one jump, 300 km)."""
    assert len(tst.meta["clock_jumps"]) >= 5
    assert np.allclose(np.diff(tst.t_s), 1.0, atol=1e-5)
    r = gnss.wls(tst)
    step = np.diff(r.clock_bias_m[:, 0])
    assert np.median(step) == pytest.approx(64.0, abs=2.0)
    assert np.max(np.abs(step - np.median(step))) < 1000.0
    raw = ds.load_urban_canyon(require_data(), repair_clock_jumps=False)
    raw_step = np.diff(gnss.wls(raw).clock_bias_m[:, 0])
    assert np.max(np.abs(raw_step)) > 0.9 * ds.MS_M


# ---- the TST recording ------------------------------------------------------------------------------

@pytest.mark.data
def test_tst_structure(tst):
    """485 epochs of TOW 46701-47185 with truth; 15-degree mask; GPS and BeiDou clocks."""
    assert tst.n_epochs == 485
    assert np.array_equal(np.round(tst.tow_s), np.arange(46701, 47186))
    assert np.all(np.isfinite(tst.truth_pos_ecef_m))
    assert tst.el_deg.min() >= 15.0
    assert list(tst.systems) == [GPS, BDS]
    n = tst.satellites_per_epoch()
    assert n.min() >= 6 and n.max() <= 20
    assert np.all(np.isfinite(tst.pr_m)) and np.all(np.isfinite(tst.prr_mps))
    assert np.all(np.linalg.norm(tst.truth_vel_ecef_mps, axis=1) < 15.0)  # at most 12.4 m/s


@pytest.mark.data
def test_tst_wls_table_figure(tst):
    """WLS with course_lib defaults lands in 15.5-18.5 m mean horizontal error (paper: 17.39 m)."""
    stats = gnss.error_stats(gnss.horizontal_errors_m(gnss.wls(tst).pos_ecef_m, tst.truth_pos_ecef_m))
    assert 15.5 <= stats["mean_m"] <= 18.5
    assert stats["availability"] == 1.0


@pytest.fixture(scope="module")
def tst_figures(tst):
    """The figures of benchmarks/urban_canyon.py, with course_lib defaults: WLS, the default EKF and
    batch FGO with Huber; the windows are notebook 14's own decomposition grid (the same call,
    studies.decomposition_grid(meas), read from the run's cache of the studies when the notebook
    computed it first)."""
    from course_lib import fgo, kalman, studies

    err = lambda p: gnss.error_stats(gnss.horizontal_errors_m(p, tst.truth_pos_ecef_m))
    cfg = fgo.GnssFgoConfig(loss="huber", use_doppler=True)
    out = {"WLS": err(gnss.wls(tst).pos_ecef_m), "EKF": err(kalman.gnss_ekf(tst).x[:, 0:3]),
           "FGO": err(fgo.solve_gnss(tst, cfg).x[:, 0:3])}
    assert studies.grid_model("huber") == cfg.replace(loss_k=studies.GRID_K["huber"])  # the grid's Huber column
    huber = {(r["estimator"], r["window"]): r["mean_m"] for r in studies.decomposition_grid(tst)
             if r["loss"] == "huber" and r["skip_s"] == 0.0}
    out["windows"] = [huber[("sliding-window FGO", w)] for w in (1, 5, 10, 30)] + [huber[("batch FGO", None)]]
    return out


@pytest.mark.data
def test_tst_table_targets(tst_figures):
    """Wen & Hsu Table 1 reproduced with library defaults: EKF below WLS, batch FGO at most 9.0 m
    mean (paper 9.45 m) with its worst epoch below 35 m (paper 31.94 m). Measured: WLS 17.3,
    EKF 5.9, FGO 5.9 m mean, FGO max 18.6 m."""
    f = tst_figures
    assert f["EKF"]["mean_m"] < f["WLS"]["mean_m"]
    assert f["FGO"]["mean_m"] <= 9.0
    assert f["FGO"]["max_m"] < 35.0
    assert all(f[k]["availability"] == 1.0 for k in ("WLS", "EKF", "FGO"))


@pytest.mark.data
def test_tst_window_table_monotone(tst_figures):
    """Causal sliding-window FGO of 1, 5, 10, 30 epochs, then the batch: each no worse than the
    previous by more than 0.3 m (measured 6.68, 6.35, 6.33, 6.41, 5.94 m); the batch of the grid is
    the batch FGO of the table."""
    w = tst_figures["windows"]
    assert w[-1] == pytest.approx(tst_figures["FGO"]["mean_m"], abs=1e-3)
    assert all(b <= a + 0.3 for a, b in zip(w, w[1:])), w
    assert w[-1] < w[0]


# ---- GSDC smartphone readers ----------------------------------------------------------------------

@pytest.mark.data
def test_gsdc_device_gnss_reader():
    """Six GPS+BeiDou epochs with ground truth; the WLS fix is within 10 m of the SPAN reference
    (open-sky Mountain View: 1.5-4.2 m measured)."""
    base = require_data(*GLP, "google_decimeter_2022")
    m = ds.load_gsdc_device_gnss(base / "device_gnss.csv", base / "ground_truth.csv")
    assert m.n_epochs == 6 and list(m.systems) == [GPS, BDS]
    e = gnss.horizontal_errors_m(gnss.wls(m).pos_ecef_m, m.truth_pos_ecef_m)
    assert np.max(e) < 10.0


@pytest.mark.data
def test_gsdc_derived_reader():
    """GSDC 2021 derived file: the hosts' timestamp shift (first epoch dropped) gives 6 epochs,
    positioned within 15 m (3.6-9.9 m measured)."""
    base = require_data(*GLP, "google_decimeter_2021")
    m = ds.load_gsdc_derived(base / "Pixel4_derived.csv", base / "Pixel4_ground_truth.csv")
    assert m.n_epochs == 6
    e = gnss.horizontal_errors_m(gnss.wls(m).pos_ecef_m, m.truth_pos_ecef_m)
    assert np.max(e) < 15.0


# ---- bad inputs ---------------------------------------------------------------------------------

def test_missing_data_says_where_to_get_it(tmp_path):
    with pytest.raises(ds.DataNotFoundError, match="global_fusion/dataset/"):
        ds.load_urban_canyon(tmp_path)
    with pytest.raises(ds.DataNotFoundError, match="GraphGNSSLib"):
        ds.load_rinex(tmp_path / "none.obs", tmp_path / "none.nav")


def _tst_copy(tmp_path):
    src = require_data(*TST)
    for name in ("COM3_190428_124409.obs", "hksc1180.19n", "hksc1180.19b", "groundTruth_TST.csv"):
        shutil.copy(src / name, tmp_path / name)
    return tmp_path


@pytest.mark.data
@pytest.mark.parametrize("cut", ["header", "mid_line", "epoch_boundary"])
def test_truncated_observation_file(tmp_path, cut):
    d = _tst_copy(tmp_path)
    obs = d / "COM3_190428_124409.obs"
    lines = obs.read_text().splitlines(True)
    i = next(j for j, ln in enumerate(lines) if ln.startswith("> 2019  4 28 13  0  0"))
    text = {"header": "".join(lines[:10]), "mid_line": "".join(lines[:i + 3]) + lines[i + 3][:20],
            "epoch_boundary": "".join(lines[:i])}[cut]
    obs.write_text(text)
    with pytest.raises(ValueError, match="truncated|not a RINEX"):
        ds.load_urban_canyon(d)


@pytest.mark.data
def test_truncated_navigation_file(tmp_path):
    d = _tst_copy(tmp_path)
    nav = d / "hksc1180.19b"
    text = nav.read_text()
    nav.write_text(text[: len(text) // 2])
    with pytest.raises(ValueError, match="truncated"):
        ds.load_urban_canyon(d)


@pytest.mark.data
def test_ground_truth_without_overlap(tmp_path):
    d = _tst_copy(tmp_path)
    gt = d / "groundTruth_TST.csv"
    rows = [ln.split(",") for ln in gt.read_text().split()]
    gt.write_text("".join(f"{r[0]},{float(r[1]) + 20000:.0f},{r[2]},{r[3]},{r[4]}\n" for r in rows))
    with pytest.raises(ValueError, match="overlap"):
        ds.load_urban_canyon(d)


@pytest.mark.data
def test_not_a_rinex_file(tmp_path):
    d = _tst_copy(tmp_path)
    (d / "hksc1180.19n").write_text("week,tow\n2051,46701\n")
    with pytest.raises(ValueError, match="not a RINEX"):
        ds.load_urban_canyon(d)
