"""course_lib.fgo against independent references: the RTS smoother (linear-Gaussian chain), WLS and
scipy.optimize.least_squares (one epoch), finite differences (every factor's Jacobian), GTSAM
(a small graph), plus the properties batch == full-length sliding window and robust down-weighting.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

from course_lib import fgo, gnss, kalman, scenarios

C = gnss.C_MPS


def simulate(n_epochs=40, n_sat=9, seed=0, two_systems=False, n_outliers=0, sigma_pr_m=3.0,
             sigma_prr_mps=0.1):
    """Hand-built GnssMeasurements: a receiver driving a circle near Hong Kong, satellites on
    26,560 km circular orbits above 30 degrees elevation, Gaussian noise, optional outliers."""
    rng = np.random.default_rng(seed)
    lat, lon = np.radians(22.3), np.radians(114.2)
    p0 = 6378137.0 * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    up = p0 / np.linalg.norm(p0)
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    north = np.cross(up, east)
    t = np.arange(n_epochs, dtype=float)
    vel = 10 * np.cos(0.05 * t)[:, None] * east + 10 * np.sin(0.05 * t)[:, None] * north
    pos = p0 + np.cumsum(vel, axis=0) - vel[0]
    dirs = []
    while len(dirs) < n_sat:
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if d @ up > 0.5:
            dirs.append(d)
    dirs = np.array(dirs)
    axes = np.cross(dirs, rng.normal(size=(n_sat, 3)))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    w = 2 * np.pi / 43082.0
    ep = np.repeat(np.arange(n_epochs), n_sat)
    i_sv = np.tile(np.arange(n_sat), n_epochs)
    ang = w * t[ep][:, None]
    ortho = np.cross(axes[i_sv], dirs[i_sv])
    p_sv = 26560e3 * (dirs[i_sv] * np.cos(ang) + ortho * np.sin(ang))
    v_sv = 26560e3 * w * (-dirs[i_sv] * np.sin(ang) + ortho * np.cos(ang))
    system = np.where(two_systems & (i_sv % 3 == 0), gnss.BDS, gnss.GPS)
    b = 3000.0 + 50.0 * t
    bias = np.column_stack([b, b + 20.0]) if two_systems else b[:, None]
    drift = np.full(n_epochs, 50.0)
    rho, _ = gnss.pseudorange(pos[ep], bias[ep, np.searchsorted(np.unique(system), system)], p_sv)
    rate, _, _ = gnss.pseudorange_rate(pos[ep], vel[ep], drift[ep], p_sv, v_sv)
    K = ep.size
    pr = rho + sigma_pr_m * rng.normal(size=K)
    nlos = np.zeros(K, bool)
    if n_outliers:
        bad = rng.choice(K, n_outliers, replace=False)
        pr[bad] += rng.uniform(60.0, 150.0, n_outliers)
        nlos[bad] = True
    return gnss.GnssMeasurements(
        t_s=t, epoch=ep, sv=np.array([("C" if s else "G") + f"{i:02d}" for s, i in zip(system, i_sv)]),
        system=system, pos_sv_ecef_m=p_sv, vel_sv_ecef_mps=v_sv, pr_m=pr,
        prr_mps=rate + sigma_prr_mps * rng.normal(size=K), sigma_pr_m=np.full(K, sigma_pr_m),
        sigma_prr_mps=np.full(K, sigma_prr_mps), cn0_dbhz=np.full(K, 45.0), el_deg=np.full(K, 45.0),
        az_deg=np.zeros(K), truth_pos_ecef_m=pos, truth_vel_ecef_mps=vel, truth_clock_bias_m=bias,
        truth_clock_drift_mps=drift, truth_nlos=nlos)


def truth_states(meas, layout):
    X = np.zeros((meas.n_epochs, layout.nx))
    X[:, 0:3] = meas.truth_pos_ecef_m
    if layout.velocity:
        X[:, layout.vel] = meas.truth_vel_ecef_mps
    X[:, layout.bias] = meas.truth_clock_bias_m
    if layout.drift:
        X[:, layout.i_drift] = meas.truth_clock_drift_mps
    return X


def start_near_truth(meas, layout, seed=1, offset_m=20.0):
    rng = np.random.default_rng(seed)
    X = truth_states(meas, layout)
    X[:, 0:3] += offset_m * rng.normal(size=(meas.n_epochs, 3))
    X[:, layout.bias] += offset_m * rng.normal(size=(meas.n_epochs, layout.n_sys))
    return X


# ---- linear-Gaussian chain == RTS smoother ------------------------------------------------------

def test_linear_chain_equals_rts_smoother():
    """Position fixes + constant-velocity + clock factors are linear: the batch MAP solution is the
    fixed-interval smoother. Reference: kalman.KalmanFilter forward + kalman.rts_smoother backward
    (an independent recursion); they agree to 1e-8 m (double-precision round-off of both)."""
    rng = np.random.default_rng(3)
    N, ns = 30, 1
    layout = fgo.StateLayout(n_sys=ns)
    n = layout.nx
    t = np.arange(N, dtype=float)
    S = np.diag([0.5, 0.8, 0.1])
    F, Q = kalman.gnss_process_model(1.0, ns, S, 2.0, 0.3)
    x_true = np.zeros((N, n))
    x_true[0] = [10.0, -5.0, 2.0, 1.0, 0.5, 0.0, 100.0, 3.0]
    for k in range(1, N):
        x_true[k] = F @ x_true[k - 1] + rng.multivariate_normal(np.zeros(n), Q)
    idx = np.r_[0:3, 6]                                  # measured: position and clock bias
    H = np.eye(n)[idx]
    R = np.diag([4.0, 4.0, 9.0, 1.0])
    z = x_true[:, idx] + rng.multivariate_normal(np.zeros(idx.size), R, size=N)
    m0, P0 = x_true[0] + 3.0, np.diag([100.0] * 3 + [10.0] * 3 + [100.0, 10.0])

    kf = kalman.KalmanFilter(m0, P0, F=F, Q=Q, H=H, R=R)
    xf, Pf = np.zeros((N, n)), np.zeros((N, n, n))
    for k in range(N):
        if k:
            kf.predict()
        kf.update(z[k])
        xf[k], Pf[k] = kf.x, kf.P
    rts = kalman.rts_smoother(xf, Pf, F, Q)

    G = fgo.FactorGraph(N, layout)
    G.add_prior(0, "all", m0, P0)
    G.add_prior(np.arange(N), idx, z, R, name="measurement")
    G.add_constant_velocity(t, S)
    G.add_clock(t, 2.0, 0.3)
    res = fgo.solve(G, np.zeros((N, n)), method="gn")
    np.testing.assert_allclose(res.x, rts.x, rtol=0, atol=1e-8)
    # the newest state's marginal covariance is the filter's (= smoother's) last covariance
    np.testing.assert_allclose(res.Sigma_newest, Pf[-1], rtol=1e-8, atol=1e-10)
    # and an inner epoch's marginal is the smoother's
    np.testing.assert_allclose(G.marginal_covariance(res.x, 10), rts.P[10], rtol=1e-7, atol=1e-10)


# ---- one epoch == WLS -----------------------------------------------------------------------------

def test_one_epoch_equals_least_squares():
    """One epoch of pseudoranges (no motion factors): FGO is weighted nonlinear least squares;
    reference scipy.optimize.least_squares on the same model (tolerances 1e-15): 1e-6 m."""
    meas = simulate(1, 8, seed=5, two_systems=True)
    cfg = fgo.GnssFgoConfig(use_doppler=False, motion=None, clock=False)
    layout = cfg.layout(meas)
    G, _ = fgo.build_gnss_graph(meas, cfg, x0=np.zeros((1, layout.nx)))
    res = fgo.solve(G, np.zeros((1, layout.nx)), method="gn")
    sys_i = np.searchsorted(meas.systems, meas.system)

    def r(x):
        rho, _ = gnss.pseudorange(np.broadcast_to(x[:3], (meas.n_rows, 3)), x[3 + sys_i], meas.pos_sv_ecef_m)
        return (rho - meas.pr_m) / meas.sigma_pr_m

    ref = scipy.optimize.least_squares(r, np.r_[meas.truth_pos_ecef_m[0] + 100, 0, 0], method="lm",
                                       xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(res.x[0, :3], ref.x[:3], atol=1e-6)
    np.testing.assert_allclose(res.x[0, 3:5], ref.x[3:5], atol=1e-6)
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)


@pytest.mark.skipif(not hasattr(gnss, "wls"), reason="gnss.wls not available")
def test_one_epoch_equals_wls():
    """FGO with one epoch and only pseudorange factors is the WLS of course_lib.gnss: 1e-4 m
    (both iterate to their own thresholds)."""
    meas = simulate(3, 8, seed=6)
    w = gnss.wls(meas)
    cfg = fgo.GnssFgoConfig(use_doppler=False, motion=None, clock=False)
    for k in range(meas.n_epochs):
        mk = meas.select_epochs(k, k + 1)
        G, X0 = fgo.build_gnss_graph(mk, cfg, x0=np.zeros((1, cfg.layout(mk).nx)))
        res = fgo.solve(G, X0, method="gn")
        np.testing.assert_allclose(res.pos_ecef_m[0], w.pos_ecef_m[k], atol=1e-4)
        np.testing.assert_allclose(res.clock_bias_m[0], np.ravel(w.clock_bias_m[k]), atol=1e-4)


# ---- Jacobians vs finite differences ------------------------------------------------------------

def _fd_check(G, x, h_pos=1e-2, rel=1e-5):
    """Central differences of residual(x) against jacobian(x), kind by kind."""
    x = x.ravel().astype(float)
    J = G.jacobian(x)
    J = J.toarray() if hasattr(J, "toarray") else np.asarray(J)
    Jfd = np.zeros_like(J)
    for j in range(x.size):
        h = h_pos * max(1.0, 1e-7 * abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        Jfd[:, j] = (G.residual(x + e) - G.residual(x - e)) / (2 * h)
    scale = np.abs(J).max(axis=1, keepdims=True) + 1e-12
    err = np.abs(J - Jfd) / scale
    return float(err.max())


@pytest.mark.parametrize("kind", ["pseudorange", "pseudorange rate", "frozen pseudorange rate",
                                  "constant velocity", "clock", "clock with jump", "Doppler velocity",
                                  "prior", "marginal prior", "IMU"])
def test_jacobian_matches_finite_differences(kind):
    meas = simulate(3, 6, seed=2, two_systems=True)
    layout = fgo.StateLayout.for_measurements(meas, velocity=kind != "Doppler velocity")
    G = fgo.FactorGraph(meas.n_epochs, layout)
    if kind == "pseudorange":
        G.add_pseudorange(meas)
    elif kind == "pseudorange rate":
        G.add_pseudorange_rate(meas)
    elif kind == "frozen pseudorange rate":
        G.add_pseudorange_rate(meas, los_pos_ecef_m=meas.truth_pos_ecef_m + 30.0)
    elif kind == "constant velocity":
        G.add_constant_velocity(meas.t_s, np.array([[1.0, 0.2, 0.0], [0.2, 0.5, 0.0], [0.0, 0.0, 0.1]]))
    elif kind == "clock":
        G.add_clock(meas.t_s, 1.0, 0.1, isb_psd_m2ps=0.01)
    elif kind == "clock with jump":
        G.add_clock(meas.t_s, 1.0, 0.1, isb_psd_m2ps=0.01, break_bias_after=[0])
    elif kind == "Doppler velocity":
        G.add_doppler_velocity(meas.t_s, meas.truth_vel_ecef_mps, np.diag([0.1, 0.2, 0.3]))
    elif kind == "prior":
        G.add_prior([0, 2], "posvel", np.zeros(6), np.diag(np.arange(1.0, 7.0)))
    elif kind == "IMU":
        G.add_imu(meas.t_s, np.ones((2, 3)), -np.ones((2, 3)), np.diag([0.1, 0.2, 0.3]))
    elif kind == "marginal prior":
        A = np.random.default_rng(0).normal(size=(layout.nx, layout.nx))
        G.add_prior(1, "all", np.ones(layout.nx), A @ A.T + np.eye(layout.nx))
    G.finalize(check_connected=False)
    x = start_near_truth(meas, layout)
    assert _fd_check(G, x) < 1e-5, kind


def test_imu_factor_with_zero_increments_is_the_constant_velocity_factor():
    meas = simulate(4, 6)
    layout = fgo.StateLayout()
    x = start_near_truth(meas, layout).ravel()
    Ga, Gb = fgo.FactorGraph(4, layout), fgo.FactorGraph(4, layout)
    Ga.add_imu(meas.t_s, np.zeros((3, 3)), np.zeros((3, 3)), 0.4)
    Gb.add_constant_velocity(meas.t_s, 0.4)
    Ga.finalize(check_connected=False), Gb.finalize(check_connected=False)
    np.testing.assert_allclose(Ga.residual(x), Gb.residual(x), rtol=1e-12, atol=1e-12)
    # and an increment shifts the prediction: p_{k+1} - p_k - dt v_k = dp makes those rows vanish
    X = x.reshape(4, 8).copy()
    dp = X[1:, :3] - X[:-1, :3] - X[:-1, 3:6]
    dv = X[1:, 3:6] - X[:-1, 3:6]
    Gc = fgo.FactorGraph(4, layout)
    Gc.add_imu(meas.t_s, dp, dv, 0.4)
    Gc.finalize(check_connected=False)
    np.testing.assert_allclose(Gc.residual(X.ravel()), 0.0, atol=1e-6)


def test_robust_weighted_jacobian_matches_finite_differences():
    """With IRLS weights fixed, residual and Jacobian are the weighted ones (consistent pair)."""
    meas = simulate(3, 6, seed=2, n_outliers=3)
    cfg = fgo.GnssFgoConfig(loss="huber", loss_k=1.345)
    layout = cfg.layout(meas)
    G, _ = fgo.build_gnss_graph(meas, cfg, x0=start_near_truth(meas, layout))
    x = start_near_truth(meas, layout).ravel()
    w = G.update_weights(x)["pseudorange"]
    assert w.min() < 0.5  # some factors are down-weighted
    assert _fd_check(G, x) < 1e-5


# ---- robust kernels, sliding windows ----------------------------------------------------------------

@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_fgo_down_weights_injected_outliers(loss):
    meas = simulate(40, 9, seed=4, n_outliers=30)
    layout = fgo.GnssFgoConfig().layout(meas)
    x0 = start_near_truth(meas, layout)
    l2 = fgo.solve_gnss(meas, fgo.GnssFgoConfig(), x0=x0)
    rob = fgo.solve_gnss(meas, fgo.GnssFgoConfig(loss=loss, loss_k=2.0), x0=l2.x)
    assert rob.converged, rob.message
    w = rob.weights["pseudorange"]
    rows = rob.graph.kinds[0].data["row"]
    nlos = meas.truth_nlos[rows]
    assert np.median(w[nlos]) < 0.1 and np.median(w[~nlos]) > 0.9
    err = lambda r: np.linalg.norm(r.pos_ecef_m - meas.truth_pos_ecef_m, axis=1).mean()
    assert err(rob) < 0.7 * err(l2)
    # the IRLS fixed point is a stationary point of the robust cost: gradient J^T psi = 0
    G = rob.graph
    x = rob.x.ravel()
    f0 = G.cost(x)
    for j in (0, 5, 40):
        e = np.zeros_like(x)
        e[j] = 1e-3
        assert abs(G.cost(x + e) - G.cost(x - e)) / 2e-3 < 1e-3 * max(1.0, f0) ** 0.5


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_solve_reaches_scipys_robust_minimum(loss):
    """The robust solve (IRLS, then Newton on rho'') ends at the minimum that
    scipy.optimize.least_squares finds with the same kernel on the pseudorange rows (its loss acts on
    z = r^2: rho_s(z) = 2 rho(sqrt(z))), started from the same point, to 1e-9 in the cost; converged
    by optim's step or gradient test in a few steps."""
    meas = simulate(20, 8, seed=6, n_outliers=12)
    k = 1.345 if loss == "huber" else 2.3849
    cfg = fgo.GnssFgoConfig(loss=loss, loss_k=k)
    G, x0 = fgo.build_gnss_graph(meas, cfg, x0=start_near_truth(meas, cfg.layout(meas)))
    res = fgo.solve(G, x0, covariance=False)
    assert res.converged and res.iterations <= 15, res.message
    n_pr = G.kind("pseudorange").n_rows

    def rho_s(z):
        out = np.vstack([z, np.ones_like(z), np.zeros_like(z)])
        zp = z[:n_pr]
        if loss == "huber":
            big, sq = zp > k * k, np.sqrt(zp)
            out[0, :n_pr] = np.where(big, 2 * k * sq - k * k, zp)
            out[1, :n_pr] = np.where(big, k / np.maximum(sq, 1e-300), 1.0)
            out[2, :n_pr] = np.where(big, -0.5 * k / np.maximum(sq * zp, 1e-300), 0.0)
        else:
            t = 1.0 + zp / k**2
            out[:, :n_pr] = [k**2 * np.log1p(zp / k**2), 1.0 / t, -1.0 / (k**2 * t * t)]
        return out

    G.reset_weights()
    ref = scipy.optimize.least_squares(G.residual, x0.ravel(), jac=lambda x: G.jacobian(x).toarray()
                                       if hasattr(G.jacobian(x), "toarray") else G.jacobian(x), loss=rho_s,
                                       method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, x_scale="jac", max_nfev=2000)
    assert res.cost <= ref.cost * (1 + 1e-9)
    assert res.cost == pytest.approx(ref.cost, rel=1e-9)


def test_full_length_sliding_window_equals_batch():
    meas = simulate(25, 8, seed=7, two_systems=True)
    cfg = fgo.GnssFgoConfig()
    x0 = start_near_truth(meas, cfg.layout(meas))
    batch = fgo.solve_gnss(meas, cfg, x0=x0, method="gn")
    sw = fgo.sliding_window(meas, meas.n_epochs, cfg, x0=x0)
    np.testing.assert_allclose(sw.last.x, batch.x, atol=1e-6)
    np.testing.assert_allclose(sw.x_lagged, batch.x, atol=1e-6)
    np.testing.assert_allclose(sw.x[-1], batch.x[-1], atol=1e-6)
    # a short window is causal: its newest estimate differs from the smoother's inner epochs
    sw5 = fgo.sliding_window(meas, 5, cfg, x0=x0)
    assert np.abs(sw5.x[:-1, :3] - batch.x[:-1, :3]).max() > 1e-3


def test_window_one_one_iteration_is_the_ekf():
    """Window 1 with marginalization and one GN step from the prediction is the EKF: the same
    prior, F, Q, R and linearization point (the predicted state). Reference:
    kalman.ExtendedKalmanFilter (Joseph form); states agree to 1e-6 m (round-off of two recursions)."""
    meas = simulate(10, 7, seed=8)
    cfg = fgo.GnssFgoConfig(use_doppler=False)
    layout = cfg.layout(meas)
    x0 = start_near_truth(meas, layout, offset_m=5.0)
    P0 = np.diag([25.0] * 3 + [4.0] * 3 + [25.0, 4.0])
    sw = fgo.sliding_window(meas, 1, cfg, x0=x0, max_iter=1, prior=(x0[0], P0))
    S = cfg.accel_psd_ecef(x0[0, :3])
    F, Q = kalman.gnss_process_model(1.0, 1, S, cfg.clock_bias_psd_m2ps, cfg.clock_drift_psd_m2ps3, cfg.isb_psd_m2ps)
    ekf = kalman.ExtendedKalmanFilter(x0[0], P0)
    for k in range(meas.n_epochs):
        if k:
            ekf.predict(F=F, Q=Q)
        rows = meas.rows_of(k)
        n_k = rows.stop - rows.start

        def h(x, rows=rows, n_k=n_k):
            return gnss.pseudorange(np.broadcast_to(x[:3], (n_k, 3)), np.full(n_k, x[6]), meas.pos_sv_ecef_m[rows])[0]

        _, Jp = gnss.pseudorange(np.broadcast_to(ekf.x[:3], (n_k, 3)), np.full(n_k, ekf.x[6]), meas.pos_sv_ecef_m[rows])
        H = np.zeros((n_k, layout.nx))
        H[:, :3], H[:, 6] = Jp, 1.0
        ekf.update(meas.pr_m[rows], h, H=H, R=np.diag(meas.sigma_pr_m[rows] ** 2))
        np.testing.assert_allclose(sw.x[k], ekf.x, atol=1e-6)
        # FGO's covariance uses J at the updated state, the EKF's H at the predicted one: the line
        # of sight moves by ~1e-7 rad over a few metres, so P differs by ~1e-7 of its size
        np.testing.assert_allclose(sw.Sigma[k], ekf.P, rtol=1e-5, atol=1e-5)


# ---- GTSAM ------------------------------------------------------------------------------------------

def test_agrees_with_gtsam_on_a_small_graph():
    """Pseudorange (GTSAM's own PseudorangeFactor, clock in seconds), frozen-LOS Doppler and
    diagonal-Q motion / clock factors (linear JacobianFactors): the same MAP estimate and cost.
    Tolerance 1e-5 m / 1e-8 relative cost: both LM solvers stopped at ~1e-12 relative decrease."""
    gtsam = pytest.importorskip("gtsam")
    meas = simulate(12, 7, seed=9)
    layout = fgo.StateLayout.for_measurements(meas)
    x_init = start_near_truth(meas, layout, offset_m=10.0)
    N, nx = meas.n_epochs, layout.nx
    Qcv = np.diag([0.3] * 3 + [0.5] * 3)
    Qck = np.diag([2.0, 0.1])
    G = fgo.FactorGraph(N, layout)
    G.add_pseudorange(meas)
    G.add_pseudorange_rate(meas, los_pos_ecef_m=x_init[:, :3])
    G.add_constant_velocity(meas.t_s, 1.0, Q=Qcv)
    G.add_clock(meas.t_s, 1.0, 1.0, Q=Qck)
    ours = fgo.solve(G, x_init, method="lm", rtol=1e-14, tol=1e-14)

    X = lambda k: gtsam.symbol("x", k)
    V = lambda k: gtsam.symbol("v", k)
    B = lambda k: gtsam.symbol("b", k)
    D = lambda k: gtsam.symbol("d", k)
    key_of = []  # column offset -> (key maker, index, scale to course_lib units)
    for j in range(nx):
        key_of.append((X, j, 1.0) if j < 3 else (V, j - 3, 1.0) if j < 6 else (B, 0, C) if j == 6 else (D, 0, 1.0))
    dims = {X: 3, V: 3, B: 1, D: 1}
    graph = gtsam.NonlinearFactorGraph()
    for i in range(meas.n_rows):
        graph.add(gtsam.PseudorangeFactor(X(int(meas.epoch[i])), B(int(meas.epoch[i])), float(meas.pr_m[i]),
                                          meas.pos_sv_ecef_m[i], 0.0,
                                          gtsam.noiseModel.Isotropic.Sigma(1, float(meas.sigma_pr_m[i]))))
    for kind in G.kinds:
        if not kind.linear:
            continue
        for r in range(kind.n_rows):  # one JacobianFactor per whitened row (at most 3 keys here)
            blocks = {}
            for col, a in zip(kind.cols[r], kind.M[r]):
                k, j = divmod(int(col), nx)
                mk, idx, scale = key_of[j]
                key = mk(k)
                blocks.setdefault(key, np.zeros((1, dims[mk])))[0, idx] += a * scale
            blocks = {key: A for key, A in blocks.items() if np.any(A)}
            args = []
            for key, A in blocks.items():
                args += [key, A]
            jf = gtsam.JacobianFactor(*args, np.array([kind.c[r]]), gtsam.noiseModel.Unit.Create(1))
            graph.add(gtsam.LinearContainerFactor(jf, _zero_values(gtsam, blocks)))
    init = gtsam.Values()
    for k in range(N):
        init.insert(X(k), x_init[k, :3]), init.insert(V(k), x_init[k, 3:6])
        init.insert(B(k), x_init[k, 6] / C), init.insert(D(k), x_init[k, 7])
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(100)
    sol = gtsam.LevenbergMarquardtOptimizer(graph, init, params).optimize()
    pos = np.array([sol.atVector(X(k)) for k in range(N)])
    bias = np.array([sol.atDouble(B(k)) for k in range(N)]) * C
    np.testing.assert_allclose(ours.pos_ecef_m, pos, atol=1e-5)
    np.testing.assert_allclose(ours.clock_bias_m[:, 0], bias, atol=1e-5)
    assert ours.cost == pytest.approx(graph.error(sol), rel=1e-8)


def _zero_values(gtsam, blocks):
    """The linearization point of a linear factor: zero, so that its error is A x - b."""
    vals = gtsam.Values()
    for key in blocks:
        ch = chr(gtsam.Symbol(key).chr())
        if ch in "xv":
            vals.insert(key, np.zeros(3))
        else:
            vals.insert(key, 0.0)
    return vals


def test_process_noise_whitener_depends_only_on_its_own_psd():
    """The constant-velocity whitener is W with W^T W = Q(dt)^-1 (process.white_acceleration_q),
    the same whatever graph was built before: a PSD of 4e-13 built after one of 1e-13 (equal when
    rounded to 12 decimals) gets its own W, half the other's, not the earlier one's."""
    from course_lib.process import white_acceleration_q

    meas = simulate(3, 6)
    layout = fgo.StateLayout()
    rows = {}
    for psd in (1e-13, 4e-13, 1e-13):
        G = fgo.FactorGraph(3, layout)
        kind = G.add_constant_velocity(meas.t_s, psd)
        dt = float(meas.t_s[1] - meas.t_s[0])
        W = np.linalg.inv(np.linalg.cholesky(white_acceleration_q(dt, psd * np.eye(3))))
        M = kind.M.reshape(-1, 6, 12)[0]          # the first factor: [-W F, W]
        np.testing.assert_allclose(M[:, 6:], W, rtol=1e-12)
        rows[psd] = M[0, 0]
    assert rows[4e-13] == pytest.approx(rows[1e-13] / 2.0, rel=1e-12)


# ---- bad inputs -------------------------------------------------------------------------------------

def test_empty_graph_is_reported():
    G = fgo.FactorGraph(3, fgo.StateLayout())
    with pytest.raises(fgo.FgoError, match="empty"):
        fgo.solve(G, np.zeros((3, 8)))
    with pytest.raises(fgo.FgoError, match="at least one epoch"):
        fgo.FactorGraph(0, fgo.StateLayout())


def test_no_pseudoranges_is_too_few_measurements():
    """Without a single pseudorange the positions are unobservable: solve_gnss says so (too few
    measurements, as the EKF's status does) instead of returning positions marked stalled."""
    meas = simulate(5, 6)
    meas.pr_m[:] = np.nan
    assert kalman.gnss_ekf(meas).status == "too_few_measurements"
    with pytest.raises(fgo.FgoError, match="too few measurements: none of the 30 rows .* has a pseudorange"):
        fgo.solve_gnss(meas)


def test_unconnected_variable_is_named():
    meas = simulate(3, 6)
    G = fgo.FactorGraph(3, fgo.StateLayout())
    G.add_pseudorange(meas)  # velocity and drift have no factor
    with pytest.raises(fgo.FgoError, match="state 'vx' of epoch 0 is not connected"):
        fgo.solve(G, np.zeros((3, 8)))


def test_unobservable_epoch_is_named():
    meas = simulate(3, 6)
    keep = ~((meas.epoch == 1) & (np.arange(meas.n_rows) % 6 < 4))  # epoch 1 keeps 2 satellites
    m2 = meas.select_rows(keep)
    cfg = fgo.GnssFgoConfig(use_doppler=False, motion=None, clock=False)
    G, _ = fgo.build_gnss_graph(m2, cfg, x0=np.zeros((3, cfg.layout(m2).nx)))
    with pytest.raises(fgo.FgoError, match="epoch 1"):
        fgo.solve(G, np.zeros((3, cfg.layout(m2).nx)))


def test_nan_measurements_and_bad_sigmas_are_rejected():
    meas = simulate(3, 6)
    layout = fgo.StateLayout()
    G = fgo.FactorGraph(3, layout)
    with pytest.raises(ValueError, match="NaN"):
        G.add_prior(0, "pos", [np.nan, 0, 0], 1.0)
    with pytest.raises(ValueError, match="positive"):
        G.add_prior(0, "pos", [0, 0, 0], 0.0)
    with pytest.raises(ValueError, match="positive"):
        G.add_prior(0, "pos", [0, 0, 0], -np.eye(3))
    v = meas.truth_vel_ecef_mps.copy()
    v[1] = np.nan
    with pytest.raises(ValueError, match="NaN at epoch 1"):
        fgo.FactorGraph(3, fgo.StateLayout(velocity=False)).add_doppler_velocity(meas.t_s, v, 0.1)
    bad = meas.copy()
    bad.pos_sv_ecef_m[4] = np.nan
    with pytest.raises(ValueError, match="satellite position is NaN at row 4"):
        G.add_pseudorange(bad)
    with pytest.raises(ValueError, match="positive"):
        G.add_constant_velocity(meas.t_s, 0.0)
    with pytest.raises(ValueError, match="x0 is NaN"):
        G2 = fgo.FactorGraph(3, layout)
        G2.add_prior([0, 1, 2], "all", np.zeros(8), 1.0)
        fgo.solve(G2, np.full((3, 8), np.nan))
    # NaN pseudoranges are missing measurements by the GnssMeasurements convention: left out
    m3 = meas.copy()
    m3.pr_m[:2] = np.nan
    G3 = fgo.FactorGraph(3, layout)
    assert G3.add_pseudorange(m3).n_factors == meas.n_rows - 2


def test_config_errors_are_clear():
    with pytest.raises(ValueError, match="motion"):
        fgo.GnssFgoConfig(motion="spline")
    with pytest.raises(ValueError, match="needs motion='cv'"):
        fgo.GnssFgoConfig(motion="doppler_velocity", use_doppler=True)
    with pytest.raises(ValueError, match="window"):
        fgo.sliding_window(simulate(3, 6), 0)


# ---- real data ---------------------------------------------------------------------------------

@pytest.mark.data
def test_real_urban_canyon_with_raw_clock_jumps():
    """The TST 2019 drive (Wen & Hsu's data) with the receiver's millisecond clock jumps left in:
    the graph cuts the bias continuity at exactly the jumps the loader reports, converges, and
    robust FGO beats the GNSS EKF in mean horizontal error (4.6 m vs 5.4 m when written)."""
    from datapaths import require_data
    from course_lib import datasets

    meas = datasets.load_urban_canyon(data_dir=require_data(), repair_clock_jumps=False)
    res = fgo.solve_gnss(meas, fgo.GnssFgoConfig(**fgo.ROBUST_CONFIG), covariance=False)
    cuts = [k for k in res.graph.kinds if k.name == "clock drift"]
    assert cuts and sorted(cuts[0].epochs + 1) == sorted(e for e, _ in meas.meta["clock_jumps"])
    err = lambda p: np.nanmean(gnss.horizontal_errors_m(p, meas.truth_pos_ecef_m))
    assert err(res.pos_ecef_m) < err(kalman.gnss_ekf(meas).pos_ecef_m) < err(gnss.wls(meas).pos_ecef_m)


def test_sliding_window_starts_in_a_stretch_with_too_few_satellites():
    """Window 1 over epochs whose first ones have 3 satellites (2 unknown clocks + position):
    without a prior it starts at the first solvable epoch (no estimate before, as the EKF) and
    converges; with a prior (an EKF's x0, P0) it estimates from epoch 0 on."""
    meas = simulate(12, 8, seed=11, two_systems=True)
    keep = ~((meas.epoch < 3) & (np.arange(meas.n_rows) % 8 >= 3))
    m = meas.select_rows(keep)
    cfg = fgo.GnssFgoConfig()
    x0 = start_near_truth(m, cfg.layout(m), offset_m=5.0)
    sw = fgo.sliding_window(m, 1, cfg, x0=x0)
    err = np.linalg.norm(sw.pos_ecef_m - m.truth_pos_ecef_m, axis=1)
    assert np.isnan(err[:3]).all() and np.all(np.isfinite(err[3:])) and err[-3:].max() < 10.0
    assert sw.converged and "no estimate before epoch 3" in sw.message
    P0 = np.diag([100.0] * 3 + [4.0] * 3 + [100.0, 100.0, 4.0])
    with_prior = fgo.sliding_window(m, 1, cfg, x0=x0, prior=(x0[0], P0))
    err = np.linalg.norm(with_prior.pos_ecef_m - m.truth_pos_ecef_m, axis=1)
    assert np.all(np.isfinite(err)) and err[-3:].max() < 10.0


# ---- no silent fallbacks ----------------------------------------------------------------------------

def test_sliding_window_length_must_be_a_whole_number():
    meas = simulate(6, 6)
    for bad in (2.5, 0, -3, True, "5"):
        with pytest.raises(ValueError, match="window must be a whole number of epochs"):
            fgo.sliding_window(meas, bad)


def test_initial_states_lets_a_programming_error_through(monkeypatch):
    """A renamed attribute (AttributeError) inside the WLS start must not turn into an all-zero start."""
    meas = simulate(6, 6)

    def broken(*a, **k):
        raise AttributeError("'GnssMeasurements' object has no attribute 'pr'")

    monkeypatch.setattr(gnss, "wls", broken)
    with pytest.raises(AttributeError, match="no attribute 'pr'"):
        fgo.initial_states(meas, fgo.StateLayout.for_measurements(meas))


def test_graph_keeps_its_bookkeeping_off_the_factor_kinds():
    """finalize, weights and windows leave every FactorKind's attributes as they were built; the
    pseudorange kind says which measurement row each factor is (meas_rows, public)."""
    meas = simulate(8, 6)
    G, x0 = fgo.build_gnss_graph(meas, fgo.GnssFgoConfig(loss="huber"))
    before = [set(vars(k)) for k in G.kinds]
    fgo.solve(G, x0, covariance=False)
    G.window(2, 5)
    assert [set(vars(k)) for k in G.kinds] == before
    assert not any(name.startswith("_") for k in G.kinds for name in vars(k))
    rows = G.kind("pseudorange").meas_rows
    np.testing.assert_array_equal(np.sort(rows), np.flatnonzero(np.isfinite(meas.pr_m)))


# ---- a wrong Jacobian is caught before iterating ------------------------------------------------------

def _wrong_sign_pseudorange(x, cols, data):
    r, vals = fgo.kinds.eval_pseudorange(x, cols, data)
    return r, -vals                       # the Jacobian of r = z - h(x): the opposite sign of r's


@pytest.mark.parametrize("solver", ["batch L2", "batch Huber (IRLS)", "sliding window"])
def test_planted_wrong_sign_jacobian_raises_jacobian_error(monkeypatch, solver):
    """Every FGO solver compares the graph's Jacobian with central differences of its residual at
    the start (optim.check_jacobian) and raises optim.JacobianError naming the sign."""
    from course_lib import optim

    if not hasattr(optim, "JacobianError"):
        pytest.skip("course_lib.optim has no check_jacobian / JacobianError yet")
    meas = simulate(12, 7, seed=4)
    monkeypatch.setattr(fgo.graph, "eval_pseudorange", _wrong_sign_pseudorange)
    with pytest.raises(optim.JacobianError, match="opposite sign|does not match"):
        if solver == "batch L2":
            fgo.solve_gnss(meas, fgo.GnssFgoConfig(), covariance=False)
        elif solver == "batch Huber (IRLS)":
            fgo.solve_gnss(meas, fgo.GnssFgoConfig(loss="huber"), covariance=False, start_from_l2=False)
        else:
            fgo.sliding_window(meas, 3, fgo.GnssFgoConfig())
    monkeypatch.undo()
    assert fgo.solve_gnss(meas, fgo.GnssFgoConfig(), covariance=False).converged   # the right sign passes


def test_irls_line_search_reaches_the_same_minimum():
    """Huber is convex: the robust solve with and without the extended IRLS steps ends at the same
    robust cost (1e-9 relative), both converged by the step test on the final Newton step."""
    meas = simulate(60, 9, seed=5, n_outliers=40)
    cfg = fgo.GnssFgoConfig(loss="huber", loss_k=1.345)
    G, x0 = fgo.build_gnss_graph(meas, cfg)
    plain = fgo.solve(G, x0, covariance=False, rtol=1e-14, max_iter=300, irls_max_iter=300)
    fast = fgo.solve(G, x0, covariance=False, rtol=1e-14, max_iter=300, irls_max_iter=300,
                     line_search=True)
    assert plain.converged and fast.converged, (plain.message, fast.message)
    assert fast.cost == pytest.approx(plain.cost, rel=1e-9)
    np.testing.assert_allclose(fast.pos_ecef_m, plain.pos_ecef_m, atol=1e-4)


def test_window_without_prior_starts_where_the_ekf_does():
    """Without a prior the window waits for the first epoch WLS can solve, as the EKF waits for its
    first fix: on the canyon drive of seed 8 (14 epochs of too few satellites at the start) both
    have no estimate there, and window 1 then tracks the EKF (the same models; it had diverged to
    14 km when it started from the interpolated guess)."""
    from course_lib import kalman, studies
    meas = scenarios.urban_canyon(seed=8, duration_s=40.0).meas
    model = studies.grid_model("none")
    ekf = kalman.gnss_ekf(meas, model)
    sw = fgo.sliding_window(meas, 1, model)
    none_ekf = np.isnan(ekf.pos_ecef_m[:, 0])
    assert none_ekf[:10].all() and not none_ekf.all()
    assert gnss.first_solvable_epoch(meas) == int(np.argmax(~none_ekf))
    np.testing.assert_array_equal(np.isnan(sw.pos_ecef_m[:, 0]), none_ekf)
    assert sw.converged and "no estimate before epoch" in sw.message
    assert np.nanmax(np.linalg.norm(sw.pos_ecef_m - ekf.pos_ecef_m, axis=1)) < 1.0
