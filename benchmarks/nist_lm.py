#!/usr/bin/env python3
"""NIST StRD nonlinear regression: course_lib LM beside scipy (MINPACK lm and trf), per problem.

    python benchmarks/nist_lm.py [--data DIR] [--json]

For each of the 27 problems and both NIST start points: the log relative error (LRE, correct
significant digits of the worst parameter vs the certified values), iterations (Jacobian
evaluations for scipy) and the median time of 3 runs. All use the same sympy-derived analytic
Jacobians and tight tolerances (1e-15). The closing line counts solves with LRE >= 6.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from nist_strd import load_all, lre  # noqa: E402

from course_lib import optim  # noqa: E402


def timed(fn, repeat=3):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, float(np.median(times))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None, help="folder with the NIST .dat files")
    ap.add_argument("--json", action="store_true", help="print one JSON list of records")
    args = ap.parse_args(argv)
    folder = args.data or Path(os.environ.get("COURSE_DATA_DIR", ROOT.parent / "shared" / "data")) / "nist_strd"
    if not folder.is_dir():
        sys.exit(f"NIST StRD files not found in {folder}: pass --data DIR (the files come from "
                 "https://www.itl.nist.gov/div898/strd/nls/nls_main.shtml)")
    warnings.simplefilter("ignore", RuntimeWarning)
    records = []
    for P in load_all(folder):
        for s, x0 in enumerate(P.starts, start=1):
            ours, t_ours = timed(lambda: optim.levenberg_marquardt(P.residual, P.jacobian, x0, tol=0.0, rtol=1e-15,
                                                                   xtol=1e-15, gtol=0.0, max_iter=3000))
            rec = {"problem": P.name, "level": P.level, "start": s,
                   "course_lib": {"lre": round(lre(ours.x, P), 2), "iterations": ours.iterations,
                                  "converged": bool(ours.converged), "time_s": t_ours}}
            for method in ("lm", "trf"):
                ref, t = timed(lambda: least_squares(P.residual, x0, jac=P.jacobian, method=method, xtol=1e-15,
                                                     ftol=1e-15, gtol=1e-15, max_nfev=20000))
                rec[f"scipy_{method}"] = {"lre": round(lre(ref.x, P), 2), "iterations": int(ref.njev or ref.nfev),
                                          "converged": bool(ref.success), "time_s": t}
            records.append(rec)
    keys = ("course_lib", "scipy_lm", "scipy_trf")
    counts = {k: sum(r[k]["lre"] >= 6 for r in records) for k in keys}
    false_ok = {k: sum(r[k]["converged"] and r[k]["lre"] < 4 for r in records) for k in keys}
    if args.json:
        print(json.dumps(records, indent=1))
        return 0
    print(f"{'problem':10s} {'level':7s} st | {'course_lib LM':>22s} | {'scipy lm (MINPACK)':>22s} | {'scipy trf':>22s}")
    print(f"{'':10s} {'':7s}    | {'LRE   it    ms':>22s} | {'LRE   it    ms':>22s} | {'LRE   it    ms':>22s}")
    for r in records:
        cells = []
        for k in keys:
            c = r[k]
            flag = "" if c["converged"] else "*"
            cells.append(f"{c['lre']:5.1f}{flag:1s} {c['iterations']:5d} {1e3 * c['time_s']:7.2f}")
        print(f"{r['problem']:10s} {r['level']:7s} {r['start']:2d} | {cells[0]:>22s} | {cells[1]:>22s} | {cells[2]:>22s}")
    n = len(records)
    t_tot = {k: sum(r[k]["time_s"] for r in records) for k in keys}
    print("(* = the solver reported failure)")
    print(f"LRE >= 6: course_lib LM {counts['course_lib']}/{n}, scipy lm {counts['scipy_lm']}/{n}, "
          f"scipy trf {counts['scipy_trf']}/{n}")
    print(f"'success' with fewer than 4 correct digits: course_lib {false_ok['course_lib']}, scipy lm "
          f"{false_ok['scipy_lm']}, scipy trf {false_ok['scipy_trf']}")
    print(f"total time: course_lib {t_tot['course_lib']:.2f} s, scipy lm {t_tot['scipy_lm']:.2f} s "
          f"({t_tot['scipy_lm'] / t_tot['course_lib']:.2f}x ours), scipy trf {t_tot['scipy_trf']:.2f} s "
          f"({t_tot['scipy_trf'] / t_tot['course_lib']:.2f}x ours)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
