"""RTK side by side: ours (RTK-EKF, RTK-FGO batch and sliding window) against RTKLIB (pyrtklib) with
matched options on the real GEONET baseline 0759/3040, and the Table 2 analogue on the simulated
canyon, static receiver and drive, with DGNSS (DD code only) and code-only FGO as baselines.

    python benchmarks/rtk.py                  # everything, 10 canyon seeds
    python benchmarks/rtk.py --json out.json  # also write {"rows": [...]}
    python benchmarks/rtk.py --seeds 2 --duration 30   # a small canyon configuration
    python benchmarks/rtk.py --no-canyon      # the real baseline only

Real baseline, both sides: kinematic, L1 only, GPS, elevation mask 15 deg, base at its header
position, ratio threshold 3, minimum lock count and GDOP limit as ours, Saastamoinen troposphere,
no ionosphere model (3.3 km: the DD cancels it), AR continuous and fix-and-hold; the figures are
computed on the epochs both solve (printed). Errors are 3D against the reference position of
real/rtklib/README.md; a wrong fix is a fixed epoch more than 10 cm from it. Time per epoch: wall
time of the run / epochs (RTKLIB's includes reading the RINEX files; ours excludes it, reported
separately). Canyon rows are means over the seeds; filters are compared with filters (RTK-EKF,
sliding-window RTK-FGO, DGNSS) and smoothers with smoothers (batch RTK-FGO, code-only batch FGO).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # progress_lines, beside this file
from progress_lines import Steps  # noqa: E402
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from course_lib import fgo, rtk, rtk_data  # noqa: E402
from course_lib.scenarios_rtk import TABLE2_PAPER, rtk_scenario  # noqa: E402

CFG = rtk.RtkConfig()
KEYS = ("dataset", "solver", "mode", "fix_rate", "wrong_fixes", "mean_m", "max_m", "time_per_epoch_s")


def rtklib_options(modear: str, cfg: rtk.RtkConfig = CFG) -> dict:
    """The RTKLIB options set to match ours (printed beside the table)."""
    return dict(mode="kinematic", nf=1, navsys="GPS", elmin_deg=cfg.elevation_mask_deg, modear=modear,
                thresar=cfg.ratio_threshold, minlock=cfg.min_lock_epochs, maxgdop=cfg.max_gdop,
                tropopt="saastamoinen", ionoopt="off", refpos="header position of 3040")


def rtklib_postpos(folder, modear: str, cfg: rtk.RtkConfig = CFG):
    """RTKLIB via pyrtklib.postpos with rtklib_options; returns GPST seconds of day (M,), positions (M, 3),
    quality flags (M,), seconds."""
    import pyrtklib as p

    o = p.prcopt_default
    o.mode, o.nf, o.elmin, o.navsys, o.refpos = p.PMODE_KINEMA, 1, np.radians(cfg.elevation_mask_deg), 1, 0
    o.modear = {"float": p.ARMODE_OFF, "fix-and-hold": p.ARMODE_FIXHOLD, "continuous": p.ARMODE_CONT}[modear]
    o.thresar[0] = cfg.ratio_threshold
    o.minlock = cfg.min_lock_epochs
    o.maxgdop = cfg.max_gdop
    o.tropopt, o.ionoopt = p.TROPOPT_SAAS, p.IONOOPT_OFF
    for i, v in enumerate(rtk_data.BASE_3040_ECEF_M):
        o.rb[i] = float(v)
    s = p.solopt_default
    s.posf = p.SOLF_XYZ
    files = [str(folder / rtk_data.RTK_BASELINE_FILES[k]) for k in ("rover", "base", "nav")]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.pos")
        buf = p.Arr1Dchar(len(out) + 1)
        for i, c in enumerate(out):
            buf[i] = c
        buf[len(out)] = "\0"
        t0 = time.perf_counter()
        ret = p.postpos(p.gtime_t(), p.gtime_t(), 0.0, 0.0, o, s, p.filopt_t(), files, 3, buf, "", "")
        dt = time.perf_counter() - t0
        if ret != 0 or not os.path.exists(out):
            raise RuntimeError(f"pyrtklib.postpos failed (return {ret})")
        rows = [ln.split() for ln in open(out) if ln.strip() and not ln.startswith("%")]
    hms = np.array([[float(v) for v in r[1].split(":")] for r in rows])
    tow = hms @ np.array([3600.0, 60.0, 1.0])  # GPST seconds of the day
    pos = np.array([[float(r[2]), float(r[3]), float(r[4])] for r in rows])
    q = np.array([int(r[5]) for r in rows])
    return tow, pos, q, dt


def _row(dataset, solver, mode, pos, fixed, truth, t_per_epoch, pos_float=None):
    e = np.linalg.norm(pos - truth, axis=-1)
    ef = e[fixed]
    row = dict(dataset=dataset, solver=solver, mode=mode, fix_rate=float(np.mean(fixed)),
               wrong_fixes=int(np.sum(ef > 0.10)), mean_m=float(np.nanmean(e)), max_m=float(np.nanmax(e)),
               fixed_mean_m=float(np.mean(ef)) if ef.size else float("nan"),
               float_mean_m=float(np.nanmean(np.linalg.norm(pos_float - truth, axis=-1))) if pos_float is not None
               else float("nan"), time_per_epoch_s=float(t_per_epoch), epochs=int(np.isfinite(e).sum()))
    return row


def real_rows(step):
    folder = rtk_data.data_path(*rtk_data.RTK_BASELINE_DIR)
    t0 = time.perf_counter()
    meas = rtk_data.load_rtk_baseline()
    t_read = time.perf_counter() - t0
    truth = rtk_data.REFERENCE_0759_ECEF_M
    libs = {}
    for mode in ("continuous", "fix-and-hold"):
        libs[mode] = rtklib_postpos(folder, mode)
    lib_float = rtklib_postpos(folder, "float")
    tow = np.round(meas.tow_s % 86_400.0, 1)
    common = np.intersect1d(np.round(libs["continuous"][0], 1), tow)
    ours_sel = np.isin(tow, common)
    rows = []
    for mode, hold in (("continuous", False), ("fix-and-hold", True)):
        step(f"real baseline: ours, {mode}")
        for name, fn in (("RTK-EKF", rtk.rtk_ekf), ("RTK-FGO batch", rtk.rtk_fgo),
                         ("RTK-FGO window 10", lambda m, **kw: rtk.rtk_fgo_window(m, 10, **kw))):
            if hold and name != "RTK-EKF":
                continue  # fix-and-hold is a filter's feedback
            res = fn(meas, hold=hold) if name == "RTK-EKF" else fn(meas)
            sel = ours_sel & np.isfinite(res.x[:, 0])
            rows.append(_row("real", name, mode, res.x[sel, :3], res.fixed[sel], truth, res.time_s / meas.n_epochs,
                             res.x_float[sel, :3]))
        tl, pl, ql, dtl = libs[mode]
        sel = np.isin(np.round(tl, 1), common)
        fsel = np.isin(np.round(lib_float[0], 1), common)
        rows.append(_row("real", "rtklib (pyrtklib)", mode, pl[sel], ql[sel] == 1, truth, dtl / len(ql),
                         lib_float[1][fsel]))
    step("real baseline: DGNSS (DD code)")
    t1 = time.perf_counter()
    dg = rtk.dd_code_positions(meas, CFG.elevation_mask_deg)
    rows.append(_row("real", "dgnss", "code", dg[ours_sel], np.zeros(ours_sel.sum(), bool), truth,
                     (time.perf_counter() - t1) / meas.n_epochs))
    return rows, t_read / meas.n_epochs, int(common.size), int(meas.n_epochs), int(len(libs["continuous"][0]))


def canyon_rows(seeds: int, duration_s: float, step):
    """Mean over seeds of every solver on the static and the driving canyon receiver."""
    rows = []
    for dataset, static in (("canyon-static", True), ("canyon-drive", False)):
        cfg = rtk.RtkConfig(accel_psd_h_m2ps3=1e-4 if static else 1.0, accel_psd_v_m2ps3=1e-4 if static else 0.1,
                            loss="cauchy", loss_k=2.3849)
        per = {}
        for seed in range(seeds):
            step(f"{dataset}, seed {seed + 1} of {seeds}")
            sc = rtk_scenario(seed, duration_s=duration_s, static=static)
            m = sc.rtk
            truth = m.truth_pos_ecef_m
            runs = {}
            for name, kind, fn in (("RTK-EKF", "filter", rtk.rtk_ekf), ("RTK-FGO window 10", "filter",
                                                                         lambda mm, c: rtk.rtk_fgo_window(mm, 10, c)),
                                   ("RTK-FGO batch", "smoother", rtk.rtk_fgo)):
                r = fn(m, cfg)
                ok = np.isfinite(r.x[:, 0])
                runs[(name, kind)] = _row(dataset, name, kind, r.x[ok, :3], r.fixed[ok], truth[ok], r.time_s / m.n_epochs,
                                          r.x_float[ok, :3])
            t1 = time.perf_counter()
            dg = rtk.dd_code_positions(m, cfg.elevation_mask_deg)
            ok = np.isfinite(dg[:, 0])
            runs[("dgnss", "filter")] = _row(dataset, "dgnss", "filter", dg[ok], np.zeros(ok.sum(), bool), truth[ok],
                                             (time.perf_counter() - t1) / m.n_epochs)
            t1 = time.perf_counter()
            g = fgo.solve_gnss(sc.rover.meas, fgo.GnssFgoConfig(**fgo.ROBUST_CONFIG))
            ok = np.isfinite(g.pos_ecef_m[:, 0])
            runs[("code-only FGO", "smoother")] = _row(dataset, "code-only FGO", "smoother", g.pos_ecef_m[ok], np.zeros(ok.sum(), bool),
                                                       truth[ok], (time.perf_counter() - t1) / m.n_epochs)
            for key, row in runs.items():
                per.setdefault(key, []).append(row)
        for (name, kind), rs in per.items():
            mean = {k: float(np.nanmean([r[k] for r in rs])) for k in ("fix_rate", "mean_m", "max_m", "fixed_mean_m",
                                                                         "float_mean_m", "time_per_epoch_s")}
            rows.append(dict(dataset=dataset, solver=name, mode=kind, wrong_fixes=float(np.mean([r["wrong_fixes"] for r in rs])),
                             seeds=seeds, **mean))
    return rows


def _print(rows):
    print(f"{'dataset':<14} {'solver':<20} {'mode':<13} {'fix rate':>8} {'wrong':>6} {'mean 3D':>9} {'max 3D':>9} "
          f"{'fixed':>8} {'float':>8} {'s/epoch':>9}")
    for r in rows:
        print(f"{r['dataset']:<14} {r['solver']:<20} {r['mode']:<13} {100 * r['fix_rate']:7.1f}% {r['wrong_fixes']:6.1f} "
              f"{r['mean_m']:8.3f}m {r['max_m']:8.3f}m {r['fixed_mean_m']:7.3f}m {r['float_mean_m']:7.3f}m "
              f"{r['time_per_epoch_s']:9.5f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write {'rows': [...]} to this file")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--duration", type=float, default=120.0, help="seconds of each canyon run")
    ap.add_argument("--no-canyon", action="store_true")
    args = ap.parse_args(argv)
    step = Steps()
    rows, t_read, n_common, n_ours, n_lib = real_rows(step)
    print("Real baseline GEONET 0759 (rover) / 3040 (base), 3.3 km, L1 GPS, kinematic")
    print("RTKLIB options (matched to ours): " + ", ".join(f"{k}={v}" for k, v in rtklib_options("continuous").items()))
    print(f"epochs: ours {n_ours}, RTKLIB {n_lib}; the figures below are on the {n_common} both solve")
    _print(rows)
    ekf = next(r for r in rows if r["solver"] == "RTK-EKF")["time_per_epoch_s"]
    lib = next(r for r in rows if r["solver"].startswith("rtklib"))["time_per_epoch_s"]
    print(f"RINEX reading + satellite positions (ours): {t_read:.5f} s/epoch; "
          f"RTK-EKF / RTKLIB time per epoch: {ekf / lib:.1f}x (goal: at most 5x)")
    if not args.no_canyon:
        crow = canyon_rows(args.seeds, args.duration, step)
        print(f"\nSimulated canyon (Table 2 analogue), mean over {args.seeds} seeds x {args.duration:.0f} s at 1 Hz, "
              "GPS+BDS, 1 km baseline, Cauchy kernel on every RTK solver; filters beside filters, smoothers beside smoothers")
        _print(crow)
        print("Wen & Hsu (ICRA 2021) Table 2, static test in Hong Kong (the paper's own figures, not rerun here):")
        for name, p in TABLE2_PAPER.items():
            print(f"  {name:<10} mean {p['mean_m']:.2f} m, std {p['std_m']:.2f} m, max {p['max_m']:.2f} m, "
                  f"fix rate {100 * p['fix_rate']:.1f} %")
        rows += crow
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": [{k: r[k] for k in KEYS} for r in rows]}, f, indent=1)


if __name__ == "__main__":
    main()
