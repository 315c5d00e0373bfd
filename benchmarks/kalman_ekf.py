#!/usr/bin/env python3
"""Per-epoch cost of the GNSS EKF: course_lib.kalman.gnss_ekf beside filterpy's EKF on the same data.

    python benchmarks/kalman_ekf.py [--repeat N] [--json FILE]

On the seeded open-sky and urban-canyon scenarios (600 epochs, GPS + BeiDou), times
  course_lib          kalman.gnss_ekf(meas) with the default robust gating ("inflate")
  course_lib, no gate kalman.gnss_ekf(meas, gating=None)
  filterpy            filterpy.kalman.ExtendedKalmanFilter fed the same x0, P0, F, Q (recorded by the
                      course_lib run), the same course_lib.gnss models as h(x) and H(x), no gating;
                      filterpy asks for H(x) and h(x) separately at the same x, so the model is
                      evaluated once per epoch and both are served from it (as course_lib does)
and prints microseconds per epoch (median of N runs, the two solvers' runs interleaved), the mean
number of measurements per epoch (pseudoranges + rates), the speed ratio filterpy / course_lib
(no gate: the same recursion) and the largest state difference between the two (they implement the
same recursion, Joseph form included). Times are CPU time of this process (time.process_time, one
BLAS thread), so other work on the machine disturbs them less; every ratio comes from one run.
--json FILE writes {"rows": [{"solver": "course_lib" | "filterpy", "scenario", "us_per_epoch",
"max_state_diff"}, ...], "course_lib_default_gating_us_per_epoch": {scenario: us}}; the
course_lib rows are the ungated filter, the one filterpy runs.
"""
from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one thread is as fast for these small matrices

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # progress_lines, beside this file
from progress_lines import Steps  # noqa: E402
import numpy as np  # noqa: E402
from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

from course_lib import gnss, kalman, scenarios  # noqa: E402


def timed(fns, repeat):
    """Run each of fns `repeat` times, interleaved; (outputs, median CPU seconds) per fn."""
    times = [[] for _ in fns]
    outs = [None] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.process_time()          # CPU time: robust to other processes sharing the cores
            outs[i] = fn()
            times[i].append(time.process_time() - t0)
    return outs, [float(np.median(t)) for t in times]


def filterpy_run(meas, ref):
    """filterpy's EKF over the epochs, from ref's first state, with ref's F and Q."""
    n, ns = ref.x.shape[1], ref.n_systems
    col_b = 6 + np.searchsorted(ref.systems, meas.system)
    slices = meas.epoch_slices()
    f = ExtendedKalmanFilter(dim_x=n, dim_z=1)
    f.x, f.P = ref.x[0].reshape(-1, 1).copy(), ref.P[0].copy()
    out = np.full_like(ref.x, np.nan)
    out[0] = ref.x[0]

    def model(x, sl):
        x = x.ravel()
        rho, J = gnss.pseudorange(x[:3], x[col_b[sl]], meas.pos_sv_ecef_m[sl])
        rate, Jp, Jv = gnss.pseudorange_rate(x[:3], x[3:6], x[6 + ns], meas.pos_sv_ecef_m[sl], meas.vel_sv_ecef_mps[sl])
        m = rho.size
        H = np.zeros((2 * m, n))
        H[:m, :3], H[np.arange(m), col_b[sl]] = J, 1.0
        H[m:, :3], H[m:, 3:6], H[m:, 6 + ns] = Jp, Jv, 1.0
        return np.concatenate([rho, rate]).reshape(-1, 1), H

    for k in range(1, meas.n_epochs):
        f.F, f.Q = ref.F[k], ref.Q[k]
        f.predict()
        sl = slices[k]
        z = np.concatenate([meas.pr_m[sl], meas.prr_mps[sl]]).reshape(-1, 1)
        R = np.diag(np.concatenate([meas.sigma_pr_m[sl], meas.sigma_prr_mps[sl]]) ** 2)
        once = {}

        def both(x, sl=sl, once=once):  # filterpy calls H(x) then h(x) at the same x: evaluate once
            key = x.tobytes()
            if key not in once:
                once.clear()
                once[key] = model(x, sl)
            return once[key]

        f.update(z, lambda x: both(x)[1], lambda x: both(x)[0], R=R)
        out[k] = f.x.ravel()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--repeat", type=int, default=5, help="runs per timing (median)")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON to FILE")
    args = ap.parse_args(argv)
    records, rows = {}, []
    step = Steps()
    for name, build in (("open sky", scenarios.open_sky), ("urban canyon", scenarios.urban_canyon)):
        step(f"{name}: course_lib, without gate, filterpy ({args.repeat} runs each)")
        meas = build().meas
        n_ep = meas.n_epochs
        m_per_epoch = float((np.isfinite(meas.pr_m).sum() + np.isfinite(meas.prr_mps).sum()) / n_ep)
        plain = kalman.gnss_ekf(meas, gating=None)
        if not np.all(np.isin(plain.epoch_status, ("init", "update"))):
            raise SystemExit(f"{name}: an epoch was not updated; the filterpy replay assumes every epoch is")
        (_, plain, fp), (t_default, t_plain, t_fp) = timed(
            [lambda: kalman.gnss_ekf(meas), lambda: kalman.gnss_ekf(meas, gating=None),
             lambda: filterpy_run(meas, plain)], args.repeat)
        diff = float(np.nanmax(np.abs(fp - plain.x)))
        records[name] = {
            "epochs": n_ep, "measurements_per_epoch": round(m_per_epoch, 1),
            "course_lib_us_per_epoch": round(1e6 * t_default / n_ep, 1),
            "course_lib_no_gate_us_per_epoch": round(1e6 * t_plain / n_ep, 1),
            "filterpy_us_per_epoch": round(1e6 * t_fp / n_ep, 1),
            "filterpy_over_course_lib": round(t_fp / t_plain, 2),
            "max_state_difference": diff,
        }
        rows += [{"solver": "course_lib", "scenario": name, "us_per_epoch": 1e6 * t_plain / n_ep, "max_state_diff": diff},
                 {"solver": "filterpy", "scenario": name, "us_per_epoch": 1e6 * t_fp / n_ep, "max_state_diff": diff}]
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "course_lib_default_gating_us_per_epoch":
                       {n: r["course_lib_us_per_epoch"] for n, r in records.items()}}, f, indent=2)
    print(f"{'scenario':14s}{'meas/epoch':>11s}{'course_lib':>12s}{'no gate':>10s}{'filterpy':>10s}"
          f"{'ratio':>7s}{'max |dx|':>11s}   [us per epoch, CPU time; ratio = filterpy / no gate]")
    for name, r in records.items():
        print(f"{name:14s}{r['measurements_per_epoch']:11.1f}{r['course_lib_us_per_epoch']:12.1f}"
              f"{r['course_lib_no_gate_us_per_epoch']:10.1f}{r['filterpy_us_per_epoch']:10.1f}"
              f"{r['filterpy_over_course_lib']:7.2f}{r['max_state_difference']:11.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
