"""GNSS/INS factor graph on the KITTI drive of the gtsam wheel: the kit's graph against GTSAM's own
pipeline (CombinedImuFactor + GPSFactor, as in GTSAM's IMUKittiExampleGPS), then GPS outages.

    python benchmarks/gnss_ins.py                  # the whole drive, outages of 10, 30 and 60 s
    python benchmarks/gnss_ins.py --epochs 120     # the first 120 GPS epochs only
    python benchmarks/gnss_ins.py --json out.json  # also write {"rows": [...]}

Same factors on both sides: the same IMU samples per interval, the same preintegration parameters
(the example's metadata: accelerometer 0.01 m/s^2/sqrt(Hz), gyro 1.75e-4 rad/s/sqrt(Hz), bias
random walks 1.67e-4 and 2.91e-6 per sqrt(s), gravity 9.8 m/s^2, no Earth rate), GPS fixes with
sigma sqrt(0.07) m (the example's precision 1/0.07), a prior on the first state (position 1 m,
velocity 1000 m/s, biases 0.1 m/s^2 and 5e-5 rad/s as the example; attitude 0.5 rad about the
initial guess, where the example leaves it free), the same initial values (positions from the fixes,
velocities by differences, yaw along the velocity, zero biases). Differences from the example: all
states are solved in one batch (Levenberg-Marquardt, GTSAM's LevenbergMarquardtOptimizer against
course_lib.fgo.solve) instead of ISAM2, and every GPS fix is used (the example uses one in ten).
CPU time by time.process_time, OPENBLAS_NUM_THREADS=1 as in CI.

Outages: GPS held out for L s starting at 60, 160, 260 and 360 s into the drive; the drift is the
horizontal distance to the held-out fixes (mean and max over them), for the error-state EKF on the
same factors (a window of 1 epoch, one Gauss-Newton step per fix), the causal sliding window of 10
epochs (10 s) with marginalization, and the batch graph (a smoother: it also uses the fixes after
each outage).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # progress_lines, beside this file
from progress_lines import Steps  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from course_lib import gnss_ins_graph as gig  # noqa: E402
from course_lib import preintegration as pre  # noqa: E402
from course_lib.datasets.kitti import load_kitti  # noqa: E402
from course_lib.rotations import so3_log  # noqa: E402

SIGMA_FIX_M = float(np.sqrt(0.07))
PRIOR_SIGMAS = np.r_[[1.0] * 3, [1000.0] * 3, [0.5] * 3, [0.1] * 3, [5e-5] * 3]
OUTAGE_STARTS_S = (60.0, 160.0, 260.0, 360.0)


def kitti_problem(n_epochs=None):
    """(drive, params, epoch times, fixes, IMU sample slices per interval): epochs are the GPS
    times from the second fix on (the example's first_gps_pose = 1)."""
    d = load_kitti()
    params = pre.PreintegrationParams.from_densities(
        sigma_accel_mps2_rthz=d.sigma_accel, sigma_gyro_radps_rthz=d.sigma_gyro, sigma_accel_bias_rw=d.sigma_accel_bias,
        sigma_gyro_bias_rw=d.sigma_gyro_bias, sigma_integration_m=d.sigma_integration, g_mps2=9.8)
    te, z = d.t_gps_s[1:], d.pos_gps_m[1:]
    if n_epochs:
        te, z = te[:n_epochs], z[:n_epochs]
    edges = np.searchsorted(d.t_imu_s, te, side="right")
    return d, params, te, z, edges


def gtsam_params(params):
    """GTSAM's PreintegrationCombinedParams equal to the kit's PreintegrationParams (no Earth rate)."""
    import gtsam

    gp = gtsam.PreintegrationCombinedParams.MakeSharedU(-float(params.gravity_n_mps2[2]))
    gp.setAccelerometerCovariance(params.accel_cov)
    gp.setGyroscopeCovariance(params.gyro_cov)
    gp.setIntegrationCovariance(params.integration_cov)
    gp.setBiasAccCovariance(params.accel_bias_rw_cov)
    gp.setBiasOmegaCovariance(params.gyro_bias_rw_cov)
    return gp


def gtsam_preintegrate(d, params, edges):
    import gtsam

    gp = gtsam_params(params)
    out = []
    for k in range(edges.size - 1):
        pim = gtsam.PreintegratedCombinedMeasurements(gp, gtsam.imuBias.ConstantBias())
        for i in range(edges[k], edges[k + 1]):
            pim.integrateMeasurement(d.f_body_mps2[i], d.omega_body_radps[i], d.dt_imu_s[i])
        out.append(pim)
    return out


def gtsam_batch(gpims, z, mask, x0, R_ref, max_iter=100):
    """GTSAM's LM on the same factors; returns (positions (N, 3), attitudes, iterations, seconds)."""
    import gtsam
    from gtsam.symbol_shorthand import B, V, X

    N = z.shape[0]
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    fix = gtsam.noiseModel.Isotropic.Sigma(3, SIGMA_FIX_M)
    for k in range(N):
        values.insert(X(k), gtsam.Pose3(gtsam.Rot3(R_ref[k]), x0[k, 0:3]))
        values.insert(V(k), x0[k, 3:6])
        values.insert(B(k), gtsam.imuBias.ConstantBias())
        if mask[k]:
            graph.add(gtsam.GPSFactor(X(k), z[k], fix))
        if k:
            graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), gpims[k - 1]))
    graph.add(gtsam.GPSFactor(X(0), z[0], gtsam.noiseModel.Isotropic.Sigma(3, PRIOR_SIGMAS[0])))
    graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(gtsam.Rot3(R_ref[0]), z[0]),
                                     gtsam.noiseModel.Diagonal.Sigmas(np.r_[PRIOR_SIGMAS[6:9], [1e6] * 3])))
    graph.add(gtsam.PriorFactorVector(V(0), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, PRIOR_SIGMAS[3])))
    graph.add(gtsam.PriorFactorConstantBias(B(0), gtsam.imuBias.ConstantBias(),
                                            gtsam.noiseModel.Diagonal.Sigmas(PRIOR_SIGMAS[9:15])))
    p = gtsam.LevenbergMarquardtParams()
    p.setMaxIterations(max_iter)
    p.setRelativeErrorTol(1e-10)
    p.setAbsoluteErrorTol(1e-10)
    t0 = time.process_time()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, p)
    res = opt.optimize()
    sec = time.process_time() - t0
    pos = np.array([res.atPose3(X(k)).translation() for k in range(N)])
    R = np.array([res.atPose3(X(k)).rotation().matrix() for k in range(N)])
    return pos, R, int(opt.iterations()), sec


def ours(pims, z, mask, R_ref, x0, *, window=None, max_iter=50, loss=None):
    G = gig.build_lc_graph(pims, R_ref, z, SIGMA_FIX_M, mask, prior=np.r_[z[0], np.zeros(12)],
                           prior_sigmas=PRIOR_SIGMAS, loss=loss)
    t0 = time.process_time()
    if window is None:
        res = gig.solve_lc(G, x0, R_ref, max_iter=max_iter)
    else:
        res = gig.sliding_window_lc(G, pims, x0[0], R_ref, window, max_iter=max_iter)
    return res, time.process_time() - t0


def outage_mask(te, length_s):
    t = te - te[0]
    out = np.zeros(te.size, bool)
    for s in OUTAGE_STARTS_S:
        out |= (t >= s) & (t < s + length_s)
    return out


def horizontal_errors(pos, z, rows):
    return np.linalg.norm(pos[rows, :2] - z[rows, :2], axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=None, help="use only the first N GPS epochs")
    ap.add_argument("--outages", type=float, nargs="*", default=[10.0, 30.0, 60.0], help="outage lengths [s]")
    ap.add_argument("--window", type=int, default=10, help="sliding-window length [epochs]")
    ap.add_argument("--json", help="write {'rows': [...]} to this file")
    args = ap.parse_args(argv)
    step = Steps()
    step("reading the KITTI files of the gtsam wheel")
    d, params, te, z, edges = kitti_problem(args.epochs)
    N = te.size
    step(f"preintegrating {edges[-1] - edges[0]} IMU samples into {N - 1} intervals (kit)")
    t0 = time.process_time()
    pims = gig.preintegrate_epochs(d.t_imu_s, d.dt_imu_s, d.f_body_mps2, d.omega_body_radps, te, params)
    t_pre_ours = time.process_time() - t0
    step("preintegrating (GTSAM)")
    t0 = time.process_time()
    gpims = gtsam_preintegrate(d, params, edges)
    t_pre_gtsam = time.process_time() - t0
    rows, every = [], np.ones(N, bool)
    x0, R_ref = gig.initial_guess(te, z)
    step("batch graph, all fixes (kit)")
    res, t_ours = ours(pims, z, every, R_ref, x0)
    step("batch graph, all fixes (GTSAM LevenbergMarquardtOptimizer)")
    pos_g, R_g, it_g, t_g = gtsam_batch(gpims, z, every, x0, R_ref)
    dpos = np.linalg.norm(res.pos_ecef_m - pos_g, axis=1)
    datt = np.degrees([np.linalg.norm(so3_log(a.T @ b)) for a, b in zip(res.R_nb, R_g)])
    e_ours, e_g = horizontal_errors(res.pos_ecef_m, z, every), horizontal_errors(pos_g, z, every)
    print(f"KITTI drive of the gtsam wheel: {N} GPS epochs over {te[-1] - te[0]:.0f} s, "
          f"{edges[-1] - edges[0]} IMU samples")
    print(f"preintegration CPU time: kit {t_pre_ours:.2f} s, GTSAM {t_pre_gtsam:.2f} s "
          f"(ratio kit / GTSAM {t_pre_ours / t_pre_gtsam:.1f})")
    print(f"batch LM, all fixes:  kit {t_ours:.2f} s, {res.iterations} iterations, converged={res.converged} "
          f"({res.status.value});  GTSAM {t_g:.2f} s, {it_g} iterations;  GTSAM / kit time {t_g / t_ours:.2f}")
    print(f"agreement kit vs GTSAM: position max {dpos.max():.2e} m, attitude max {datt.max():.2e} deg")
    print(f"fit to the fixes (horizontal): kit mean {e_ours.mean():.3f} m max {e_ours.max():.3f} m; "
          f"GTSAM mean {e_g.mean():.3f} m max {e_g.max():.3f} m")
    rows += [dict(dataset="kitti", solver="batch", mean_m=float(e_ours.mean()), max_m=float(e_ours.max()),
                  time_s=t_ours, iterations=int(res.iterations)),
             dict(dataset="kitti", solver="gtsam", mean_m=float(e_g.mean()), max_m=float(e_g.max()), time_s=t_g,
                  iterations=it_g)]
    step(f"sliding window of {args.window} epochs, all fixes (kit)")
    win, t_win = ours(pims, z, every, R_ref, x0, window=args.window, max_iter=20)
    print(f"sliding window {args.window} epochs: {t_win / N * 1e3:.1f} ms CPU per epoch (real time needs < "
          f"{1e3 * np.median(np.diff(te)):.0f} ms at the GPS rate), converged={win.converged}")
    print()
    print(f"{'outage':>8} {'solver':<28} {'mean drift m':>12} {'max drift m':>12} {'CPU s':>8}")
    for L in args.outages:
        held = outage_mask(te, L)
        if not held.any():
            continue
        mask = ~held
        x0o, R_refo = gig.initial_guess(te, z, mask)
        step(f"outages of {L:.0f} s: EKF, window, batch, GTSAM")
        runs = [("ekf (window 1, one GN step)", dict(window=1, max_iter=1)),
                (f"window {args.window}", dict(window=args.window, max_iter=20)), ("batch", {})]
        for name, kw in runs:
            r, t = ours(pims, z, mask, R_refo, x0o, **kw)
            e = horizontal_errors(r.pos_ecef_m, z, held)
            print(f"{L:>7.0f}s {name:<28} {e.mean():>12.2f} {e.max():>12.2f} {t:>8.2f}")
            rows.append(dict(dataset="kitti", solver=f"{name}, outages {L:.0f} s", mean_m=float(e.mean()),
                             max_m=float(e.max()), time_s=t, iterations=int(r.iterations)))
        pg, _, itg, tg = gtsam_batch(gpims, z, mask, x0o, R_refo)
        e = horizontal_errors(pg, z, held)
        print(f"{L:>7.0f}s {'gtsam batch':<28} {e.mean():>12.2f} {e.max():>12.2f} {tg:>8.2f}")
        rows.append(dict(dataset="kitti", solver=f"gtsam, outages {L:.0f} s", mean_m=float(e.mean()),
                         max_m=float(e.max()), time_s=tg, iterations=itg))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows}, f, indent=1)
    step("done")


if __name__ == "__main__":
    main()
