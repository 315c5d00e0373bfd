#!/usr/bin/env python3
"""Wen & Hsu (ICRA 2021) Table 1 on the Hong Kong TST urban canyon: WLS, EKF and FGO beside the paper.

    python benchmarks/urban_canyon.py [--data DIR] [--json]

DIR: the data folder (holding real/graphgnsslib/gps_solution_TST) or any recording folder in the
same layout (one RINEX obs file, GPS/BeiDou nav files, a ground-truth CSV); default
$COURSE_DATA_DIR, then ../shared/data. Everything runs with course_lib defaults (no tuning
for this recording):
  WLS  gnss.wls (goGPS C/N0-elevation weights from datasets)
  EKF  kalman.gnss_ekf (pseudorange + Doppler, constant velocity + clock)
  FGO  fgo.solve_gnss, batch, pseudorange + Doppler factors, Huber kernel on the pseudoranges
Then the causal sliding-window FGO (the estimate of the newest epoch of each window) for
windows of 1, 5, 10 and 30 epochs beside the batch, and the split of the FGO gain (robust
kernel only: each epoch on its own; Doppler and motion factors only, without the kernel; both).
Horizontal errors [m] in the ENU frame of the ground truth.
--json prints {"estimators": {"WLS": {...}, "EKF": {...}, "FGO": {...}}, "windows": {...}}.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one thread is as fast for this work

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from course_lib import datasets, fgo, gnss, kalman  # noqa: E402

WINDOWS = (1, 5, 10, 30)
FGO_CONFIG = dict(loss="huber", use_doppler=True)


def load(data: Path | None):
    if data is not None and data.is_dir() and any(p.suffix.lower() == ".obs" for p in data.iterdir()):
        return datasets.load_rinex_folder(data)
    return datasets.load_urban_canyon(data)


def stats(meas, pos_ecef_m) -> dict:
    return gnss.error_stats(gnss.horizontal_errors_m(pos_ecef_m, meas.truth_pos_ecef_m))


def run(meas, windows=WINDOWS) -> dict:
    """All figures of the benchmark for one recording (dicts of error_stats), and timings [s].

    The window table and the gain split are fgo.window_study and fgo.gain_split (the study of
    notebook 13) with this benchmark's Huber kernel."""
    out, seconds = {"estimators": {}, "windows": {}, "gain_split": {}}, {}
    config = fgo.GnssFgoConfig(**FGO_CONFIG)

    def timed(name, fn):
        t0 = time.perf_counter()
        res = fn()
        seconds[name] = time.perf_counter() - t0
        return res

    wls = timed("WLS", lambda: gnss.wls(meas))
    out["estimators"]["WLS"] = stats(meas, wls.pos_ecef_m)
    out["estimators"]["EKF"] = stats(meas, timed("EKF", lambda: kalman.gnss_ekf(meas)).x[:, 0:3])
    out["estimators"]["FGO"] = stats(meas, timed("FGO", lambda: fgo.solve_gnss(meas, config)).x[:, 0:3])
    study = timed("windows", lambda: fgo.window_study(meas, windows=[w for w in windows if w > 1], config=config,
                                                      lagged=False))
    for w in windows:
        key = "FGO window 1, iterated" if w == 1 else f"FGO window {w} causal"
        out["windows"][str(w)] = stats(meas, study[key])
    out["windows"]["batch"] = stats(meas, study["FGO batch"])
    split = timed("gain split", lambda: fgo.gain_split(meas, config=config, wls_result=wls))
    labels = {"WLS": "WLS (neither)", "robust only": "Huber only", "time only": "Doppler + motion only",
              "robust + time": "Huber + Doppler"}
    for k, pos in split.items():
        out["gain_split"][labels.get(k, k)] = stats(meas, pos)
    return out, seconds


def _row(name, s, paper=None) -> str:
    line = f"  {name:<22s} {s['mean_m']:7.2f} {s['std_m']:7.2f} {s['max_m']:7.2f} {s['availability']:7.3f}"
    if paper:
        line += f"   | {paper['mean_m']:7.2f} {paper['std_m']:7.2f} {paper['max_m']:7.2f}"
    return line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="data folder or recording folder")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        meas = load(args.data)
    except datasets.DataNotFoundError as exc:
        sys.exit(str(exc))
    t_load = time.perf_counter() - t0
    out, seconds = run(meas)
    if args.json:
        print(json.dumps({"estimators": out["estimators"], "windows": {k: v["mean_m"] for k, v in out["windows"].items()}}))
        return 0
    is_tst = meas.meta.get("source") == datasets.URBAN_CANYON_FILES["obs"]
    n_sat = meas.satellites_per_epoch()
    print(f"{meas.meta.get('source')}: {meas.n_epochs} epochs, {n_sat.min()}-{n_sat.max()} satellites "
          f"(GPS+BeiDou, mask {meas.meta.get('el_mask_deg', 0):.0f} deg), "
          f"{len(meas.meta.get('clock_jumps', []))} receiver clock jumps repaired")
    print("\nHorizontal error [m]      mean     std     max   avail" + ("   |  paper: mean   std     max" if is_tst else ""))
    labels = {"WLS": "WLS", "EKF": "EKF (pr + Doppler)", "FGO": "FGO (batch, Huber)"}
    for k, s in out["estimators"].items():
        print(_row(labels[k], s, datasets.PAPER_TABLE[k] if is_tst else None))
    print("\nSliding-window FGO, causal (newest epoch of each window), same factors as the batch")
    for k, s in out["windows"].items():
        print(_row(f"window {k}" if k != "batch" else "batch (all epochs)", s))
    print("\nWhere the FGO gain comes from (batch)")
    for k, s in out["gain_split"].items():
        print(_row(k, s))
    total = t_load + sum(seconds.values())
    print(f"\nseconds: load {t_load:.1f}, " + ", ".join(f"{k} {v:.1f}" for k, v in seconds.items())
          + f"; total {total:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
