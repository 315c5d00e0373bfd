"""GNSS/INS factor graph with the full navigation state per GNSS epoch (floor 2b).

Built on the preintegration of course_lib.preintegration and the factor-graph machinery of
course_lib.fgo (notebooks/12_factor_graphs.ipynb); measured against GTSAM in benchmarks/gnss_ins.py.

State of epoch k (course_lib.fgo.StateLayout, 15 numbers, loosely coupled):

    x_k = [p_k (3) m, v_k (3) m/s, phi_k (3) rad, b_a,k (3) m/s^2, b_g,k (3) rad/s]

in a local level navigation frame n (ENU, z up). The attitude lives on SO(3): C_b^n(k) =
R_ref,k Exp(phi_k), with phi_k a rotation vector about a fixed reference attitude R_ref,k per epoch
(the chart; the kit's ZYX Euler angles at the interfaces: ``att_rpy_rad``). Every optimizer of
course_lib.optim / course_lib.fgo then runs unchanged on x, and the Jacobians carry J_r(phi_k).

Factors (all whitened, r = h(x) - z):
  * IMU preintegration between consecutive epochs (course_lib.preintegration, GTSAM's
    CombinedImuFactor): the state j predicted from state i (R_p, p_p, v_p, Preintegrated.predict
    with the bias-corrected increments at b_i) against state j, in GTSAM 4.3's convention,
        r_R = Log(R_j^T R_p),   R_p = R_i Delta R
        r_p = J_l(r_R)^-1 R_j^T (p_p - p_j),  p_p = p_i + v_i T + g T^2 / 2 + R_i Delta p
        r_v = J_l(r_R)^-1 R_j^T (v_p - v_j),  v_p = v_i + g T + R_i Delta v
        r_b = b_i - b_j                                          (the bias random walk)
    i.e. the SE_2(3) logarithm of X_j^-1 X_p (J_l the left Jacobian of SO(3));
    whitened by the 15 x 15 covariance of the combined preintegration in the residual's coordinates
    (Preintegrated.residual_covariance);
  * GNSS position fixes (loosely coupled): r = (p_k - z_k) / sigma, with any robust kernel of
    course_lib.robust (Huber, Cauchy, ...);
  * a prior on the first state.
The IMU factor's prediction has gravity and no Earth rate (course_lib.preintegration states what
it includes; a PreintegrationParams with an Earth rate is refused here).

Solved batch by course_lib.fgo.solve (Levenberg-Marquardt on the banded normal equations, the
Jacobian checked against central differences first) or as a causal sliding window with
marginalization (fgo.window.slide, marginalize_oldest); both report through the kit's result protocol.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import fgo
from ._validate import as_array
from .fgo.layout import StateLayout, StateViews
from .fgo.solve import Status
from .fgo.window import slide, summarize_windows
from .preintegration import Preintegrated, PreintegrationParams, tangent_terms
from .rotations import R_from_rpy, rpy_from_R, skew_stack, so3_exp, so3_log, so3_right_jacobian, \
    so3_right_jacobian_inv

__all__ = ["LAYOUT", "InertialResult", "preintegrate_epochs", "initial_guess", "build_lc_graph", "solve_lc",
           "sliding_window_lc", "attitudes"]

LAYOUT = StateLayout(n_sys=0, velocity=True, drift=False,
                     extra=("phi_x", "phi_y", "phi_z", "ba_x", "ba_y", "ba_z", "bg_x", "bg_y", "bg_z"))
"""[p (0:3), v (3:6), phi (6:9), b_a (9:12), b_g (12:15)]."""
NX = LAYOUT.nx
P, V, A, BA, BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)


def preintegrate_epochs(t_imu_s, dt_imu_s, f_body_mps2, omega_body_radps, t_epoch_s, params: PreintegrationParams,
                        b_accel_mps2=(0.0, 0.0, 0.0), b_gyro_radps=(0.0, 0.0, 0.0)) -> list:
    """One combined Preintegrated per interval (t_k, t_k+1]: the samples stamped in it, each held for
    its own dt_imu_s (the sample at t covers (t - dt, t], as GTSAM's KITTI example integrates them)."""
    t_imu = as_array("t_imu_s", t_imu_s, ndim=1)
    te = as_array("t_epoch_s", t_epoch_s, ndim=1)
    if te.size < 2 or np.any(np.diff(te) <= 0):
        raise ValueError("t_epoch_s must hold at least two strictly increasing epoch times [s]")
    f = as_array("f_body_mps2", f_body_mps2, shape=(t_imu.size, 3))
    w = as_array("omega_body_radps", omega_body_radps, shape=(t_imu.size, 3))
    dt = as_array("dt_imu_s", dt_imu_s, shape=(t_imu.size,))
    edges = np.searchsorted(t_imu, te, side="right")
    pims = []
    for k in range(te.size - 1):
        lo, hi = edges[k], edges[k + 1]
        if hi <= lo:
            raise ValueError(f"no IMU sample between epochs {k} and {k + 1} (t = {te[k]:.3f} .. {te[k + 1]:.3f} s)")
        pim = Preintegrated(params, b_accel_mps2, b_gyro_radps, combined=True)
        pims.append(pim.integrate_many(f[lo:hi], w[lo:hi], dt[lo:hi]))
    return pims


def initial_guess(t_s, pos_m, fix_mask=None) -> tuple:
    """(x0 (N, 15), R_ref (N, 3, 3)) from position fixes: positions (interpolated where fix_mask is
    False), velocities by differences, yaw from the velocity (roll = pitch = 0), biases 0; the
    reference attitudes are these guesses (phi = 0)."""
    t = as_array("t_s", t_s, ndim=1)
    p = as_array("pos_m", pos_m, shape=(t.size, 3))
    ok = np.ones(t.size, bool) if fix_mask is None else np.asarray(fix_mask, bool)
    if ok.sum() < 2:
        raise ValueError("initial_guess needs at least two position fixes")
    pos = np.column_stack([np.interp(t, t[ok], p[ok, i]) for i in range(3)])
    vel = np.gradient(pos, t, axis=0)
    yaw = np.arctan2(vel[:, 1], vel[:, 0])
    R_ref = np.stack([R_from_rpy([0.0, 0.0, y]) for y in yaw])
    x0 = np.zeros((t.size, NX))
    x0[:, P], x0[:, V] = pos, vel
    return x0, R_ref


def attitudes(x, R_ref) -> np.ndarray:
    """C_b^n of every epoch, R_ref,k Exp(phi_k) (N, 3, 3)."""
    x = np.asarray(x, float).reshape(-1, NX)
    return np.asarray(R_ref) @ so3_exp(x[:, A])


def _imu_data(pims, R_ref, g):
    """Per-row data of the IMU kind (each factor's 15 rows carry its arrays)."""
    F = len(pims)
    xi0 = np.stack([np.r_[m.theta, m.delta_p_m, m.delta_v_mps] for m in pims])
    W = np.stack([np.linalg.inv(np.linalg.cholesky(m.residual_covariance())) for m in pims])
    per = {"xi0": xi0, "Ha": np.stack([m.H_bias_accel for m in pims]), "Hg": np.stack([m.H_bias_gyro for m in pims]),
           "T": np.array([m.dt_s for m in pims]), "W": W,
           "bhat": np.stack([np.r_[m.b_accel_hat, m.b_gyro_hat] for m in pims]),
           "Ri": np.asarray(R_ref[:F]), "Rj": np.asarray(R_ref[1:F + 1]), "g": np.broadcast_to(g, (F, 3))}
    return {k: np.repeat(np.asarray(v), 15, axis=0) for k, v in per.items()}


def _mT(M):
    return np.swapaxes(M, -1, -2)


def eval_imu(x, cols, data):
    """Whitened residual (R,) and Jacobian rows (R, 30) of the IMU factors (module docstring)."""
    c = cols[::15]
    d = {k: v[::15] for k, v in data.items()}
    xi_, xj_ = x[c[:, :15]], x[c[:, 15:]]
    F = c.shape[0]
    Jri, Jrj = so3_right_jacobian(xi_[:, A]), so3_right_jacobian(xj_[:, A])
    Ri, Rj = d["Ri"] @ so3_exp(xi_[:, A]), d["Rj"] @ so3_exp(xj_[:, A])
    db = xi_[:, 9:15] - d["bhat"]
    xi = d["xi0"] + np.einsum("fij,fj->fi", d["Ha"], db[:, :3]) + np.einsum("fij,fj->fi", d["Hg"], db[:, 3:])
    th, dp, dv = xi[:, 0:3], xi[:, 3:6], xi[:, 6:9]
    T, g = d["T"][:, None], d["g"]
    E = so3_exp(th)
    Rjt = _mT(Rj)
    RjtRi = Rjt @ Ri
    N_ = RjtRi @ E                                  # R_j^T R_p, R_p = R_i Delta R
    rR = so3_log(N_)
    rp = np.einsum("fij,fj->fi", Rjt, xi_[:, P] + xi_[:, V] * T + 0.5 * g * T * T
                   + np.einsum("fij,fj->fi", Ri, dp) - xj_[:, P])
    rv = np.einsum("fij,fj->fi", Rjt, xi_[:, V] + g * T + np.einsum("fij,fj->fi", Ri, dv) - xj_[:, V])
    rb = xi_[:, 9:15] - xj_[:, 9:15]
    J = np.zeros((F, 15, 30))
    JrNi = so3_right_jacobian_inv(rR)
    Dth = JrNi @ so3_right_jacobian(th)             # d r_R / d theta
    J[:, 0:3, 6:9] = JrNi @ _mT(E) @ Jri
    J[:, 0:3, 21:24] = -JrNi @ _mT(N_) @ Jrj
    J[:, 0:3, 9:12], J[:, 0:3, 12:15] = Dth @ d["Ha"][:, 0:3], Dth @ d["Hg"][:, 0:3]
    for row, res, inc in ((3, rp, dp), (6, rv, dv)):
        J[:, row:row + 3, 6:9] = -RjtRi @ skew_stack(inc) @ Jri
        J[:, row:row + 3, 21:24] = skew_stack(res) @ Jrj
        J[:, row:row + 3, 9:12] = RjtRi @ d["Ha"][:, row:row + 3]
        J[:, row:row + 3, 12:15] = RjtRi @ d["Hg"][:, row:row + 3]
    J[:, 3:6, 0:3], J[:, 3:6, 3:6], J[:, 3:6, 15:18] = Rjt, Rjt * T[:, :, None], -Rjt
    J[:, 6:9, 3:6], J[:, 6:9, 18:21] = Rjt, -Rjt
    J[:, 9:15, 9:15] = np.eye(6)
    J[:, 9:15, 24:30] = -np.eye(6)
    # SE_2(3) logarithm: position and velocity rows are J_l(r_R)^-1 y, differentiated through r_R too
    out = [rR]
    for row, y in ((3, rp), (6, rv)):
        _, _, Jl_inv, _, D = tangent_terms(-rR, y)      # J_l(w)^-1 = J_r(-w)^-1; d/dw = -d/d(-w)
        J[:, row:row + 3] = Jl_inv @ J[:, row:row + 3] - D @ J[:, 0:3]
        out.append(np.einsum("fij,fj->fi", Jl_inv, y))
    r = np.hstack(out + [rb])
    W = d["W"]
    return np.einsum("fij,fj->fi", W, r).ravel(), (W @ J).reshape(F * 15, 30)


def build_lc_graph(pims, R_ref, pos_fix_m, sigma_fix_m: float, fix_mask=None, *, loss=None, prior=None,
                   prior_sigmas=None) -> fgo.FactorGraph:
    """The loosely coupled graph: IMU factors between consecutive epochs, position fixes where
    fix_mask is True (sigma_fix_m [m], robust kernel `loss`), and a prior on epoch 0:
    prior = mean (15,) (default: the fix, zero velocity and biases, phi 0) with prior_sigmas (15,)."""
    N = len(pims) + 1
    R_ref = as_array("R_ref", R_ref, shape=(N, 3, 3))
    z = as_array("pos_fix_m", pos_fix_m, shape=(N, 3), finite=False)
    ok = np.isfinite(z).all(1) if fix_mask is None else np.asarray(fix_mask, bool) & np.isfinite(z).all(1)
    g = pims[0].params.gravity_n_mps2
    if any(np.any(m.params.omega_coriolis_n_radps) for m in pims):
        raise ValueError("the graph's IMU factor has no Earth-rate terms: give PreintegrationParams with "
                         "omega_coriolis_n_radps = 0")
    G = fgo.FactorGraph(N, LAYOUT)
    k = np.arange(N - 1)
    cols = np.hstack([k[:, None] * NX + np.arange(NX), (k[:, None] + 1) * NX + np.arange(NX)])
    G.add_kind("imu", np.repeat(cols, 15, axis=0), 15, eval_imu, _imu_data(pims, R_ref, g), epochs=k)
    G.add_prior(np.flatnonzero(ok), "pos", z[ok], float(sigma_fix_m), loss=loss, name="position")
    if prior_sigmas is not None:
        mean = np.zeros(NX) if prior is None else as_array("prior", prior, shape=(NX,))
        if prior is None:
            mean[P] = z[0] if ok[0] else 0.0
        s = as_array("prior_sigmas", prior_sigmas, shape=(NX,), finite=False)
        keep = np.isfinite(s)
        G.add_prior(0, np.flatnonzero(keep), mean[keep], s[keep], name="prior")
    return G


@dataclass
class InertialResult(StateViews):
    """x (N, 15) [p, v, phi, b_a, b_g]; R_nb (N, 3, 3) attitudes C_b^n; cov: the newest state's
    covariance (batch); converged / status / message
    / iterations as course_lib.fgo (first-order optimality); fgo: the underlying FgoResult (batch)
    or None; iterations_per_window (window runs)."""

    x: np.ndarray
    layout: StateLayout
    R_nb: np.ndarray
    converged: bool
    status: Status
    message: str
    iterations: int
    fgo: object = None
    iterations_per_window: np.ndarray | None = None

    @property
    def cov(self):
        """Covariance of the newest state (15, 15), in the graph's error coordinates, as
        course_lib.fgo.FgoResult.cov (batch); None for window runs, which keep no joint covariance."""
        return None if self.fgo is None else self.fgo.cov

    @property
    def att_rpy_rad(self) -> np.ndarray:
        return rpy_from_R(self.R_nb)

    @property
    def b_accel_mps2(self) -> np.ndarray:
        return self.x[:, BA]

    @property
    def b_gyro_radps(self) -> np.ndarray:
        return self.x[:, BG]


def solve_lc(graph: fgo.FactorGraph, x0, R_ref, *, max_iter: int = 50, check_jacobian: bool = True,
             **kw) -> InertialResult:
    """Batch solve (fgo.solve, Levenberg-Marquardt); kw go to fgo.solve (tol, covariance, ...)."""
    kw.setdefault("covariance", False)
    res = fgo.solve(graph, x0, method="lm", max_iter=max_iter, check_jacobian=check_jacobian, **kw)
    return InertialResult(x=res.x, layout=LAYOUT, R_nb=attitudes(res.x, R_ref), converged=res.converged,
                          status=res.status, message=res.message, iterations=res.iterations, fgo=res)


def _predict(pim: Preintegrated, x_i, R_i, R_ref_j) -> np.ndarray:
    """The next state predicted by the preintegrated IMU (the window's warm start)."""
    R_j, p_j, v_j = pim.predict(R_i, x_i[P], x_i[V], x_i[BA], x_i[BG])
    x = x_i.copy()
    x[P], x[V], x[A] = p_j, v_j, so3_log(R_ref_j.T @ R_j)
    return x


def sliding_window_lc(graph: fgo.FactorGraph, pims, x_first, R_ref, window: int, *, prior=None,
                      max_iter: int = 10, check_jacobian: bool = True) -> InertialResult:
    """Causal sliding window over the batch graph's factors: at epoch k solve epochs
    k - window + 1 .. k, the oldest folded into a Gaussian prior on the next by the Schur complement
    (fgo.window.slide, marginalize_oldest). The warm start of a new epoch is the IMU prediction from the
    previous estimate (nothing of the future). Row k of x is the estimate at epoch k using epochs
    <= k. window=1 with max_iter=1 is the error-state EKF on the same factors (prediction by the
    marginalized IMU factor, one Gauss-Newton update per fix); window=1 iterated the iterated EKF.
    prior: (mean (15,), Sigma (15, 15)) on epoch 0 (the batch graph's prior factor is inside `graph`
    already and applies to the first window)."""
    if isinstance(window, bool) or int(window) < 1:
        raise ValueError(f"window must be a whole number of epochs >= 1, got {window!r}")
    W, N = int(window), graph.N
    R_ref = as_array("R_ref", R_ref, shape=(N, 3, 3))
    if check_jacobian:
        fgo.check_graph_jacobian(graph, np.tile(as_array("x_first", x_first, shape=(NX,)), (N, 1)))
    out = np.full((N, NX), np.nan)
    iters = np.zeros(N, np.int64)
    not_conv = []
    Xw = np.asarray(x_first, float)[None].copy()
    start = 0
    for k in range(N):
        if k:
            x_new = _predict(pims[k - 1], Xw[-1], R_ref[k - 1] @ so3_exp(Xw[-1, A]), R_ref[k])
            Xw, start, prior, _ = slide(graph, Xw, x_new, W, start, prior)
        G = graph.window(start, k)
        if prior is not None:
            G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
        res = fgo.solve(G, Xw, method="gn" if max_iter == 1 else "lm", max_iter=max_iter, check_jacobian=False,
                        covariance=False)
        Xw = res.x.copy()
        out[k], iters[k] = Xw[-1], res.iterations
        if res.status != Status.CONVERGED:
            not_conv.append((k, res.status))
    status, msg = summarize_windows(not_conv, N, 0, max_iter)
    return InertialResult(x=out, layout=LAYOUT, R_nb=attitudes(out, R_ref), converged=status is Status.CONVERGED,
                          status=status, message=msg, iterations=int(iters.sum()), iterations_per_window=iters)
