#!/usr/bin/env python3
"""Batch GNSS FGO at 600, 3600 and 10000 epochs: course_lib vs GTSAM vs scipy least_squares.

One problem, three solvers, one run (python benchmarks/fgo_scaling.py [--json]):
  data      course_lib.scenarios.urban_canyon(seed=2021, duration_s=N): GPS + BeiDou, about 14
            satellites per epoch, NLOS outliers; x0 from epoch-by-epoch WLS (fgo.initial_states),
            computed once per size and shared (not timed).
  factors   pseudorange (nonlinear, Earth-rotation term); pseudorange rate with the line of sight
            frozen at the x0 positions (linear in v, d); constant velocity with a diagonal Q
            (sigma_p 0.5 m, sigma_v 0.7 m/s per second); clock bias + drift with a diagonal Q
            (sigma_b 1 m, sigma_d 1 m/s per second). loss 'huber': Huber (k = 1.345), 'cauchy':
            Cauchy (k = 2.3849), on the pseudoranges. A diagonal Q keeps every factor on at most
            three variables, so GTSAM can take them as JacobianFactors (its Python API builds those
            on one to three keys).
  course_lib  fgo.FactorGraph + fgo.solve: course_lib.optim.levenberg_marquardt with the banded
            Cholesky step for L2; for a kernel IRLS then Newton steps on the banded normal equations
            (each IRLS step extended along its direction while the robust cost falls,
            fgo.solve(line_search=True)); relative cost-change tolerance --tol (1e-9).
  gtsam     configured as its users would: NonlinearFactorGraph with the built-in
            gtsam.PseudorangeFactor (its clock key in seconds), noiseModel.Robust with
            mEstimator.Huber(1.345) / Cauchy(2.3849) for the robust runs, the linear factors as
            LinearContainerFactor(JacobianFactor); LevenbergMarquardtOptimizer with its default
            parameters (ordering, multifrontal Cholesky, damping) except the relative error
            tolerance, set to --tol like course_lib's (what "the same cost" needs).
  gtsam-defaults  the same with GTSAM's default tolerances (relative 1e-5): the setup of the
            quick comparisons, fewer iterations and a cost that stops short (its cost_rel_diff).
  scipy     scipy.optimize.least_squares(method='trf') on course_lib's residual and sparse
            Jacobian (tr_solver='lsmr' is what trf uses for a sparse J), tolerances 1e-12;
            Huber / Cauchy via a loss callable applied to the pseudorange rows only.
  course_lib-window  fgo.sliding_window (window --window, 10) with GnssFgoConfig(loss=...) on the
            first --window-epochs (300) epochs of the smallest size: the causal estimator's cost
            per epoch (robust losses only).
  --baseline DIR  also times the course_lib found in DIR (a checkout of an earlier commit, e.g.
            `git worktree add /tmp/before HEAD~5`) on the same problems, as "baseline".
cost_rel_diff: |cost - reference| / reference, the reference being course_lib's cost at tolerance
1e-12 (its converged minimum). A solver whose cost_rel_diff exceeds SAME_COST (1e-6) has not
converged to the minimum: it is marked "not converged" and left out of the ratios.
Times: CPU time (time.process_time) of build (graph construction) and solve, median of --runs runs
(default 3; a measurement whose runs pass 300 s stops early and says so in "runs"), each solver and
size in a fresh subprocess with OPENBLAS_NUM_THREADS=1; every ratio comes from this one run. Ratios
to course_lib: of build + solve and of solve alone. floor (course_lib): its iterations times the CPU
time of one banded Cholesky solve plus one evaluation of every factor kind (residuals and Jacobian
values) at x0; x_floor = solve / floor. peak_mem_mb: the process's peak resident set size (VmHWM,
Linux /proc) over build + solve, reset before building (so it includes the interpreter, libraries
and the measurement arrays, about 150-250 MB, and counts C++ memory too).
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # progress_lines, beside this file
from progress_lines import Steps  # noqa: E402
import numpy as np  # noqa: E402

SIGMA_P_M, SIGMA_V_MPS, SIGMA_B_M, SIGMA_D_MPS = 0.5, 0.7, 1.0, 1.0
HUBER_K = 1.345
CAUCHY_K = 2.3849
TOL = 1e-9
REF_TOL = 1e-12
SAME_COST = 1e-6
SOLVERS = ("course_lib", "gtsam", "gtsam-defaults", "scipy")
WINDOW, WINDOW_EPOCHS = 10, 300


# ---- the shared problem ------------------------------------------------------------------------------

def make_problem(n_epochs: int, path: Path) -> None:
    from course_lib import fgo, scenarios

    meas = scenarios.urban_canyon(seed=2021, duration_s=float(n_epochs)).meas
    layout = fgo.StateLayout.for_measurements(meas)
    x0 = fgo.initial_states(meas, layout)
    with open(path, "wb") as f:
        pickle.dump((meas, x0), f)


def course_lib_loss(loss):
    from course_lib import robust

    return {"l2": None, "huber": robust.Huber(HUBER_K), "cauchy": robust.Cauchy(CAUCHY_K)}[loss]


def course_lib_graph(meas, x0, loss):
    from course_lib import fgo

    layout = fgo.StateLayout.for_measurements(meas)
    ns = layout.n_sys
    G = fgo.FactorGraph(meas.n_epochs, layout)
    G.add_pseudorange(meas, loss=course_lib_loss(loss))
    G.add_pseudorange_rate(meas, los_pos_ecef_m=x0[:, :3])
    G.add_constant_velocity(meas.t_s, 1.0, Q=np.diag([SIGMA_P_M**2] * 3 + [SIGMA_V_MPS**2] * 3))
    G.add_clock(meas.t_s, 1.0, 1.0, Q=np.diag([SIGMA_B_M**2] * ns + [SIGMA_D_MPS**2]))
    G.finalize()
    return G


def run_course_lib(meas, x0, loss):
    from course_lib import fgo

    t0 = time.process_time()
    G = course_lib_graph(meas, x0, loss)
    t1 = time.process_time()
    res = fgo.solve(G, x0, method="lm", tol=0.0, rtol=TOL, covariance=False, check_jacobian=False,
                    line_search=loss != "l2")
    t2 = time.process_time()
    return t1 - t0, t2 - t1, res.iterations, res.cost, res.x


def floor_s(G, x0, reps: int = 5) -> float:
    """CPU time of one banded Cholesky solve of G's normal equations plus one evaluation of every
    factor kind (residuals and Jacobian values) at x0: the least one Gauss-Newton step can cost."""
    import scipy.linalg as sla

    x = x0.ravel()
    ab = G.information_banded(x)
    g = G.gradient(x)
    t0 = time.process_time()
    for _ in range(reps):
        cb = sla.cholesky_banded(ab, lower=False, check_finite=False)
        sla.cho_solve_banded((cb, False), g, check_finite=False)
    t1 = time.process_time()
    for _ in range(reps):
        [k.evaluate(x) for k in G.kinds]
    t2 = time.process_time()
    return (t2 - t0) / reps


def run_window(meas, x0, loss):
    """fgo.sliding_window on the first WINDOW_EPOCHS epochs: (build, solve, mean iterations per
    window, final cost of the last window, x); its floor per epoch is set by child()."""
    from course_lib import fgo

    m = meas.select_epochs(0, min(WINDOW_EPOCHS, meas.n_epochs))
    cfg = fgo.GnssFgoConfig(loss=loss, loss_k=HUBER_K if loss == "huber" else CAUCHY_K)
    t0 = time.process_time()
    sw = fgo.sliding_window(m, WINDOW, cfg, check_jacobian=False)
    t1 = time.process_time()
    return 0.0, t1 - t0, float(np.mean(sw.iterations[sw.iterations > 0])), float(sw.last.cost), sw.x


def window_floor_s(meas, loss) -> float:
    """floor_s of one window graph (epochs WINDOW..2 WINDOW-1 of the sliding window's graph)."""
    from course_lib import fgo

    m = meas.select_epochs(0, min(WINDOW_EPOCHS, meas.n_epochs))
    G_full, X = fgo.build_gnss_graph(m, fgo.GnssFgoConfig(loss=loss))
    G = G_full.window(WINDOW, 2 * WINDOW - 1)
    G.finalize(check_connected=False)
    return floor_s(G, X[WINDOW:2 * WINDOW])


def reference_cost(meas, x0, loss) -> float:
    """course_lib's converged minimum (tolerance REF_TOL), what every solver's cost is compared with."""
    from course_lib import fgo

    return float(fgo.solve(course_lib_graph(meas, x0, loss), x0, method="lm", tol=0.0, rtol=REF_TOL, xtol=0.0,
                           covariance=False, line_search=loss != "l2", max_iter=500, irls_max_iter=500).cost)


def run_gtsam_defaults(meas, x0, loss):
    return run_gtsam(meas, x0, loss, defaults=True)


def run_gtsam(meas, x0, loss, defaults: bool = False):
    import gtsam
    from course_lib import gnss

    C = gnss.C_MPS
    t0 = time.process_time()
    N = meas.n_epochs
    systems = list(meas.systems)
    ns = len(systems)
    X = [gtsam.symbol("x", k) for k in range(N)]
    V = [gtsam.symbol("v", k) for k in range(N)]
    D = [gtsam.symbol("d", k) for k in range(N)]
    B = [[gtsam.symbol(chr(ord("a") + s), k) for k in range(N)] for s in range(ns)]
    graph = gtsam.NonlinearFactorGraph()
    ok = np.flatnonzero(np.isfinite(meas.pr_m))
    sys_i = np.searchsorted(systems, meas.system)
    kernel = (gtsam.noiseModel.mEstimator.Huber.Create(HUBER_K) if loss == "huber" else
              gtsam.noiseModel.mEstimator.Cauchy.Create(CAUCHY_K))
    for i in ok:
        k = int(meas.epoch[i])
        model = gtsam.noiseModel.Isotropic.Sigma(1, float(meas.sigma_pr_m[i]))
        if loss != "l2":
            model = gtsam.noiseModel.Robust.Create(kernel, model)
        graph.add(gtsam.PseudorangeFactor(X[k], B[sys_i[i]][k], float(meas.pr_m[i]), meas.pos_sv_ecef_m[i],
                                          0.0, model))

    def zeros(*keys_dims):
        v = gtsam.Values()
        for key, dim in keys_dims:
            v.insert(key, np.zeros(3)) if dim == 3 else v.insert(key, 0.0)
        return v

    def add_linear(jf, *keys_dims):
        graph.add(gtsam.LinearContainerFactor(jf, zeros(*keys_dims)))

    # Doppler with the line of sight frozen at x0: A_v v + d = z - rate0
    okr = np.flatnonzero(np.isfinite(meas.prr_mps))
    rate0, _, J_vel = gnss.pseudorange_rate(x0[meas.epoch[okr], :3], np.zeros((okr.size, 3)), np.zeros(okr.size),
                                            meas.pos_sv_ecef_m[okr], meas.vel_sv_ecef_mps[okr])
    edges = np.searchsorted(meas.epoch[okr], np.arange(N + 1))
    for k in range(N):
        sl = slice(edges[k], edges[k + 1])
        if sl.start == sl.stop:
            continue
        rows = okr[sl]
        jf = gtsam.JacobianFactor(V[k], J_vel[sl], D[k], np.ones((rows.size, 1)),
                                  meas.prr_mps[rows] - rate0[sl],
                                  gtsam.noiseModel.Diagonal.Sigmas(meas.sigma_prr_mps[rows]))
        add_linear(jf, (V[k], 3), (D[k], 1))
    I3 = np.eye(3)
    for k in range(N - 1):
        dt = float(meas.t_s[k + 1] - meas.t_s[k])
        add_linear(gtsam.JacobianFactor(X[k + 1], I3, X[k], -I3, V[k], -dt * I3, np.zeros(3),
                                        gtsam.noiseModel.Isotropic.Sigma(3, SIGMA_P_M)), (X[k + 1], 3), (X[k], 3), (V[k], 3))
        add_linear(gtsam.JacobianFactor(V[k + 1], I3, V[k], -I3, np.zeros(3),
                                        gtsam.noiseModel.Isotropic.Sigma(3, SIGMA_V_MPS)), (V[k + 1], 3), (V[k], 3))
        for s in range(ns):
            add_linear(gtsam.JacobianFactor(B[s][k + 1], np.array([[C]]), B[s][k], np.array([[-C]]), D[k],
                                            np.array([[-dt]]), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, SIGMA_B_M)),
                       (B[s][k + 1], 1), (B[s][k], 1), (D[k], 1))
        add_linear(gtsam.JacobianFactor(D[k + 1], np.ones((1, 1)), D[k], -np.ones((1, 1)), np.zeros(1),
                                        gtsam.noiseModel.Isotropic.Sigma(1, SIGMA_D_MPS)), (D[k + 1], 1), (D[k], 1))
    init = gtsam.Values()
    for k in range(N):
        init.insert(X[k], x0[k, 0:3])
        init.insert(V[k], x0[k, 3:6])
        for s in range(ns):
            init.insert(B[s][k], float(x0[k, 6 + s] / C))
        init.insert(D[k], float(x0[k, 6 + ns]))
    params = gtsam.LevenbergMarquardtParams()
    if not defaults:
        params.setRelativeErrorTol(TOL)
        params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(200)
    t1 = time.process_time()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, init, params)
    sol = opt.optimize()
    t2 = time.process_time()
    x = np.zeros_like(x0)
    for k in range(N):
        x[k, 0:3] = sol.atVector(X[k])
        x[k, 3:6] = sol.atVector(V[k])
        for s in range(ns):
            x[k, 6 + s] = sol.atDouble(B[s][k]) * C
        x[k, 6 + ns] = sol.atDouble(D[k])
    return t1 - t0, t2 - t1, int(opt.iterations()), float(graph.error(sol)), x


def _pr_loss(n_pr: int, loss: str):
    """scipy's loss callable rho(z), z = f^2 (cost 1/2 sum rho), Huber or Cauchy on the first n_pr
    (pseudorange) rows, plain least squares on the others."""
    if loss == "huber":
        k2 = HUBER_K**2

        def kernel(zp):
            big = zp > k2
            sq = np.sqrt(zp[big])
            out = np.stack([zp.copy(), np.ones_like(zp), np.zeros_like(zp)])
            out[0, big], out[1, big], out[2, big] = 2.0 * HUBER_K * sq - k2, HUBER_K / sq, -0.5 * HUBER_K / (sq * zp[big])
            return out
    else:
        k2 = CAUCHY_K**2

        def kernel(zp):
            t = 1.0 + zp / k2
            return np.stack([k2 * np.log1p(zp / k2), 1.0 / t, -1.0 / (k2 * t * t)])

    def rho_fn(z):
        rho = np.empty((3, z.size))
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
        rho[:, :n_pr] = kernel(z[:n_pr])
        return rho

    return rho_fn


def run_scipy(meas, x0, loss):
    import scipy.optimize

    t0 = time.process_time()
    G = course_lib_graph(meas, x0, loss)
    n_pr = G.kind("pseudorange").n_rows
    t1 = time.process_time()
    kw = {} if loss == "l2" else {"loss": _pr_loss(n_pr, loss)}
    res = scipy.optimize.least_squares(G.residual, x0.ravel(), jac=G.jacobian, method="trf",
                                       ftol=TOL, xtol=TOL, gtol=TOL, max_nfev=500, x_scale="jac", **kw)
    t2 = time.process_time()
    return t1 - t0, t2 - t1, int(res.nfev), float(res.cost), res.x.reshape(x0.shape)


RUNNERS = {"course_lib": run_course_lib, "gtsam": run_gtsam, "gtsam-defaults": run_gtsam_defaults,
           "scipy": run_scipy, "baseline": run_course_lib, "course_lib-window": run_window,
           "baseline-window": run_window}


# ---- one measurement, in its own process ----------------------------------------------------------

def _rss_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0
    return float("nan")


def child(solver: str, problem: Path, loss: str, runs: int, out: Path, budget_s: float = 300.0) -> None:
    with open(problem, "rb") as f:
        meas, x0 = pickle.load(f)
    RUNNERS[solver](meas, x0, loss) if meas.n_epochs <= 600 else None  # warm imports and caches
    builds, solves, peak = [], [], 0.0
    t_start = time.perf_counter()
    for _ in range(runs):
        if builds and time.perf_counter() - t_start > budget_s:
            break  # a very slow solver (GTSAM with Huber at 10,000 epochs) is timed fewer times
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")  # reset the peak RSS (VmHWM) to the current RSS
        except OSError:
            pass
        b, s, it, cost, x = RUNNERS[solver](meas, x0, loss)
        peak = max(peak, _rss_mb("VmHWM"))
        builds.append(b)
        solves.append(s)
    np.save(out.with_suffix(".npy"), x)
    rec = {"solver": solver, "epochs": int(meas.n_epochs), "loss": loss, "build_s": statistics.median(builds),
           "solve_s": statistics.median(solves), "iterations": it, "final_cost": float(cost),
           "peak_mem_mb": peak, "runs": len(builds)}
    if solver == "course_lib":
        rec["floor_s"] = it * floor_s(course_lib_graph(meas, x0, loss), x0)
    elif solver.endswith("-window"):
        rec["epochs"] = min(WINDOW_EPOCHS, int(meas.n_epochs))
        if solver == "course_lib-window":   # per epoch: one window solve of `it` steps
            rec["floor_s"] = rec["epochs"] * it * window_floor_s(meas, loss)
    if "floor_s" in rec:
        rec["x_floor"] = rec["solve_s"] / rec["floor_s"]
    out.write_text(json.dumps(rec))


def measure(solver, problem, loss, runs, tmp, baseline=None):
    out = Path(tmp) / f"{solver}_{problem.stem}_{loss}.json"
    cmd = [sys.executable, __file__, "--tol", repr(TOL), "--child", solver, str(problem), loss, str(runs), str(out)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    if solver.startswith("baseline"):   # the course_lib of another checkout
        env["PYTHONPATH"] = str(baseline)
    subprocess.run(cmd, check=True, env=env)
    rec = json.loads(out.read_text())
    return rec, np.load(out.with_suffix(".npy"))


def _ratios(group: list) -> None:
    """Mark each record converged (cost within SAME_COST of the reference) and, for those that are,
    give the ratios of build + solve and of solve alone to course_lib's (not converged: None)."""
    ref = next((r for r in group if r["solver"] in ("course_lib", "course_lib-window")), None)
    for r in group:
        r["converged"] = bool(r["cost_rel_diff"] <= SAME_COST)
        ok = ref is not None and r["converged"]
        r["ratio_to_course_lib"] = (r["build_s"] + r["solve_s"]) / (ref["build_s"] + ref["solve_s"]) if ok else None
        r["solve_ratio_to_course_lib"] = r["solve_s"] / ref["solve_s"] if ok else None


def _fmt(v, spec):
    return "n/c".rjust(int(spec.split(".")[0] or 0)) if v is None else format(v, spec)


def _print_table(records) -> None:
    print(f"{'solver':17s} {'epochs':>6s} {'loss':6s} {'build s':>8s} {'solve s':>8s} {'total s':>8s} "
          f"{'x c_lib':>8s} {'x solve':>8s} {'iter':>6s} {'final cost':>15s} {'rel diff':>9s} {'max dp m':>9s} "
          f"{'x floor':>7s} {'peak MB':>8s}")
    for r in records:
        it = f"{r['iterations']:6.1f}" if isinstance(r["iterations"], float) else f"{r['iterations']:6d}"
        print(f"{r['solver']:17s} {r['epochs']:6d} {r['loss']:6s} {r['build_s']:8.3f} {r['solve_s']:8.3f} "
              f"{r['build_s'] + r['solve_s']:8.3f} {_fmt(r['ratio_to_course_lib'], '8.1f')} "
              f"{_fmt(r['solve_ratio_to_course_lib'], '8.1f')} {it} {r['final_cost']:15.6f} {r['cost_rel_diff']:9.1e} "
              f"{r.get('max_pos_diff_m', float('nan')):9.1e} {r.get('x_floor', float('nan')):7.1f} {r['peak_mem_mb']:8.0f}"
              + ("" if r["converged"] else "  not converged (cost above the minimum): not ranked"))


def _print_summary(records) -> None:
    cl = {(r["epochs"], r["loss"]): r for r in records if r["solver"] == "course_lib"}
    if (3600, "l2") in cl and (10000, "l2") in cl:
        a, b = cl[(3600, "l2")], cl[(10000, "l2")]
        print(f"course_lib 10000 / 3600 epochs (L2, CPU time of build + solve): "
              f"{(b['build_s'] + b['solve_s']) / (a['build_s'] + a['solve_s']):.2f}x (linear: 2.78x)")
    for (n, loss), c in sorted(cl.items()):
        a = {r["solver"]: r for r in records if r["epochs"] == n and r["loss"] == loss}
        line = f"{n} epochs {loss}: course_lib {c['iterations']} iterations, solve {c['x_floor']:.1f}x the floor"
        g = a.get("gtsam")
        if g is not None:
            line += (f"; GTSAM / course_lib = {_fmt(g['ratio_to_course_lib'], '.1f')}x (build + solve), "
                     f"{_fmt(g['solve_ratio_to_course_lib'], '.1f')}x (solve), iterations {g['iterations']} / "
                     f"{c['iterations']}, cost rel. diff {g['cost_rel_diff']:.1e} / {c['cost_rel_diff']:.1e}")
        base = a.get("baseline")
        if base is not None:
            line += f"; baseline / course_lib (solve) = {_fmt(base['solve_ratio_to_course_lib'], '.2f')}x"
        print(line)
    for r in records:
        if r["solver"] == "course_lib-window":
            base = next((b for b in records if b["solver"] == "baseline-window" and b["loss"] == r["loss"]), None)
            print(f"sliding window {WINDOW}, {r['epochs']} epochs {r['loss']}: {1e3 * r['solve_s'] / r['epochs']:.2f} ms "
                  f"per epoch, {r['iterations']:.1f} iterations per window, {r['x_floor']:.1f}x the floor"
                  + ("" if base is None else f"; baseline / course_lib = {_fmt(base['solve_ratio_to_course_lib'], '.2f')}x"))
    print(f"tolerance {TOL:g} (relative cost change) for course_lib and gtsam; reference cost: course_lib at "
          f"{REF_TOL:g}; not converged: cost more than {SAME_COST:g} above it (not ranked, n/c); iterations: "
          "LM / IRLS / Newton steps, scipy function evaluations; times: CPU; peak MB: process VmHWM")


def main(argv=None) -> int:
    global TOL
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON list of records")
    ap.add_argument("--epochs", type=int, nargs="+", default=[600, 3600, 10000])
    ap.add_argument("--losses", nargs="+", default=["l2", "huber", "cauchy"], choices=["l2", "huber", "cauchy"])
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--runs", type=int, default=3, help="runs per measurement (the median is reported)")
    ap.add_argument("--tol", type=float, default=TOL, help="relative cost-change tolerance of every solver")
    ap.add_argument("--no-window", action="store_true", help="leave the sliding-window measurement out")
    ap.add_argument("--baseline", type=Path, help="a checkout whose course_lib is timed beside this one")
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    TOL = args.tol
    if args.child:
        solver, problem, loss, runs, out = args.child
        child(solver, Path(problem), loss, int(runs), Path(out))
        return 0
    try:
        import gtsam  # noqa: F401
    except ImportError:
        args.solvers = [s for s in args.solvers if not s.startswith("gtsam")]
        print("gtsam is not installed: it is left out", file=sys.stderr)
    solvers = list(args.solvers) + (["baseline"] if args.baseline else [])
    records = []
    step = Steps(quiet=args.json)
    with tempfile.TemporaryDirectory(prefix="fgo_bench_") as tmp:
        for n in args.epochs:
            problem = Path(tmp) / f"problem_{n}.pkl"
            make_problem(n, problem)
            with open(problem, "rb") as f:
                meas, x0 = pickle.load(f)
            for loss in args.losses:
                ref_cost = reference_cost(meas, x0, loss)
                sols, group = {}, []
                for solver in solvers:
                    rec, x = measure(solver, problem, loss, args.runs, tmp, args.baseline)
                    sols[solver] = x
                    group.append(rec)
                    step(f"{solver} {n} epochs {loss}: build {rec['build_s']:.3f} s, solve {rec['solve_s']:.3f} s")
                for rec in group:
                    rec["max_pos_diff_m"] = float(np.abs(sols[rec["solver"]][:, :3] - sols[solvers[0]][:, :3]).max())
                    rec["cost_rel_diff"] = abs(rec["final_cost"] - ref_cost) / ref_cost
                    rec["reference_cost"] = ref_cost
                _ratios(group)
                records += group
            if n == min(args.epochs) and not args.no_window and "course_lib" in solvers:
                for loss in [lo for lo in args.losses if lo != "l2"]:
                    group = []
                    for solver in ["course_lib-window"] + (["baseline-window"] if args.baseline else []):
                        rec, _ = measure(solver, problem, loss, args.runs, tmp, args.baseline)
                        rec["cost_rel_diff"] = 0.0       # causal estimates: no common minimum to compare
                        rec["max_pos_diff_m"] = float("nan")
                        group.append(rec)
                        step(f"{solver} {rec['epochs']} epochs {loss}: {1e3 * rec['solve_s'] / rec['epochs']:.2f} ms/epoch")
                    _ratios(group)
                    records += group
    if args.json:
        print(json.dumps(records, indent=1))
        return 0
    _print_table(records)
    _print_summary(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
