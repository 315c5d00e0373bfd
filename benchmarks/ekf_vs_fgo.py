#!/usr/bin/env python3
"""The tables of notebooks/13_ekf_vs_fgo.ipynb over 10 seeds: mean and spread across seeds.

python benchmarks/ekf_vs_fgo.py [--json] [--seeds 1 2 ...] [--duration 600] [--window-duration 240]

For every seed of course_lib.scenarios.urban_canyon (default seeds 1..10, plus the default 2021
reported apart), the horizontal-error statistics (course_lib.gnss.error_stats: MEAN / STD / MAX /
availability) of
  main table    WLS, EKF (kalman.gnss_ekf), FGO L2 and FGO (Cauchy) batch over the whole drive;
  window table  fgo.window_study on the first --window-duration seconds: EKF, FGO window 1 with one
                iteration, window 1 iterated, windows 5, 10, 30 (lagged, i.e. when an epoch leaves
                the window), batch;
  gain split    fgo.gain_split: WLS, robust kernel only, time correlation only, both.
Printed: per row the mean over seeds of each statistic and its standard deviation across seeds, and
how many seeds satisfy FGO < EKF < WLS (mean error) and a monotonically falling window table.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

WINDOW_ROWS = ["EKF", "FGO window 1, 1 iteration", "FGO window 1, iterated", "FGO window 5", "FGO window 10",
               "FGO window 30", "FGO batch"]


def one_seed(seed: int, duration_s: float, window_duration_s: float) -> dict:
    from course_lib import fgo, gnss, kalman, scenarios

    meas = scenarios.urban_canyon(seed=seed, duration_s=duration_s).meas
    truth = meas.truth_pos_ecef_m
    stats = lambda p, t=truth: gnss.error_stats(gnss.horizontal_errors_m(p, t))
    wls = gnss.wls(meas)
    layout = fgo.StateLayout.for_measurements(meas)
    X0 = fgo.initial_states(meas, layout)
    l2 = fgo.solve_gnss(meas, fgo.GnssFgoConfig(), x0=X0, covariance=False)
    cauchy = fgo.solve_gnss(meas, fgo.GnssFgoConfig(**fgo.ROBUST_CONFIG), x0=l2.x, covariance=False,
                            start_from_l2=False)
    main = {"WLS": stats(wls.pos_ecef_m), "EKF": stats(kalman.gnss_ekf(meas).pos_ecef_m),
            "FGO L2": stats(l2.pos_ecef_m), "FGO": stats(cauchy.pos_ecef_m)}
    n_w = int(min(meas.n_epochs, round(window_duration_s)))
    part = meas.select_epochs(0, n_w)
    study = fgo.window_study(part, windows=(5, 10, 30), x0=X0[:n_w])
    window = {name: stats(study[name], part.truth_pos_ecef_m) for name in WINDOW_ROWS}
    split = {name: stats(p) for name, p in fgo.gain_split(meas, x0=X0, wls_result=wls).items()}
    return {"seed": seed, "main": main, "window": window, "gain_split": split}


def aggregate(records: list, table: str) -> dict:
    rows = records[0][table].keys()
    out = {}
    for row in rows:
        out[row] = {}
        for key in ("mean_m", "std_m", "max_m", "availability"):
            v = np.array([r[table][row][key] for r in records], dtype=float)
            out[row][key] = float(np.nanmean(v))
            out[row][key + "_spread"] = float(np.nanstd(v))
    return out


def print_table(title: str, agg: dict) -> None:
    print(f"\n{title}")
    print(f"{'':32s}{'MEAN':>14s}{'STD':>14s}{'MAX':>15s}{'avail':>8s}")
    for row, s in agg.items():
        print(f"{row:32s}{s['mean_m']:7.2f} ±{s['mean_m_spread']:5.2f}{s['std_m']:7.2f} ±{s['std_m_spread']:5.2f}"
              f"{s['max_m']:8.2f} ±{s['max_m_spread']:5.2f}{s['availability']:8.1%}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the per-seed records and aggregates as JSON")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    ap.add_argument("--duration", type=float, default=600.0, help="scenario length [s]")
    ap.add_argument("--window-duration", type=float, default=240.0,
                    help="length of the part the window table runs on [s] (sliding windows are slow)")
    args = ap.parse_args(argv)
    default = one_seed(2021, args.duration, args.window_duration)
    records = []
    for seed in args.seeds:
        records.append(one_seed(seed, args.duration, args.window_duration))
        if not args.json:
            m = records[-1]["main"]
            print(f"seed {seed:3d}: mean error WLS {m['WLS']['mean_m']:.2f}, EKF {m['EKF']['mean_m']:.2f}, "
                  f"FGO {m['FGO']['mean_m']:.2f} m", file=sys.stderr, flush=True)
    order_ok = [r["main"]["FGO"]["mean_m"] < r["main"]["EKF"]["mean_m"] < r["main"]["WLS"]["mean_m"] for r in records]
    mono = []
    for r in records:  # from window 1 iterated on, each row no worse than the previous (5 % slack)
        v = [r["window"][name]["mean_m"] for name in WINDOW_ROWS[2:]]
        mono.append(all(b <= 1.05 * a for a, b in zip(v, v[1:])))
    aggregates = {t: aggregate(records, t) for t in ("main", "window", "gain_split")}
    if args.json:
        print(json.dumps({"default_seed": default, "seeds": records, "aggregates": aggregates,
                          "fgo_lt_ekf_lt_wls": sum(order_ok), "window_table_monotone": sum(mono)}, indent=1))
        return 0
    d = default["main"]
    print(f"default scenario (seed 2021): mean error WLS {d['WLS']['mean_m']:.2f}, EKF {d['EKF']['mean_m']:.2f}, "
          f"FGO {d['FGO']['mean_m']:.2f} m")
    n = len(records)
    print_table(f"horizontal error over {n} seeds (mean ± spread across seeds), {args.duration:.0f} s drives", aggregates["main"])
    print_table(f"window table, first {args.window_duration:.0f} s (windows lagged)", aggregates["window"])
    print_table("gain split", aggregates["gain_split"])
    print(f"\nFGO < EKF < WLS (mean error): {sum(order_ok)} of {n} seeds")
    print(f"window table falling from window 1 iterated to batch (5 % slack): {sum(mono)} of {n} seeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
