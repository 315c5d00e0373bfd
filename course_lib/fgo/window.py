"""Causal sliding-window factor graph optimization with marginalization (course_lib.fgo, floor 2b).
Derived in notebooks/12_factor_graphs.ipynb; compared with the EKF in notebooks/13_ekf_vs_fgo.ipynb.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .. import gnss
from .._validate import as_array
from .graph import FactorGraph
from .gnss_graph import GnssFgoConfig, build_gnss_graph
from .layout import FgoError, StateLayout, StateViews
from .solve import FgoResult, Status, check_graph_jacobian, solve

__all__ = ["SlidingWindowResult", "sliding_window", "marginalize_oldest", "weak_sigmas", "summarize_windows", "slide"]


@dataclass
class SlidingWindowResult(StateViews):
    """x (N, nx): causal estimates, row k the newest state of the window ending at epoch k (a
    filter's output, using epochs <= k only); cov (N, nx, nx) its marginal covariance (also as Sigma);
    x_lagged (N, nx): the estimate of epoch k when it leaves the window (a fixed-lag smoother,
    using epochs <= k + window - 1; the last window's states at the end); iterations (N,) GN/LM
    steps per window; window: the window length; last: the last window's FgoResult;
    converged / status / message: every window's solve converged (status CONVERGED), else the
    status of the first window that did not and how many did not (max_iter=1 windows are one
    Gauss-Newton step by request: MAX_ITER)."""

    x: np.ndarray
    layout: StateLayout
    cov: np.ndarray
    iterations: np.ndarray
    window: int
    x_lagged: np.ndarray | None = None
    last: FgoResult | None = None
    converged: bool = False
    status: Status = Status.MAX_ITER
    message: str = ""

    @property
    def Sigma(self) -> np.ndarray:
        """The causal estimates' covariances (the same array as cov)."""
        return self.cov

    @property
    def pos_lagged_ecef_m(self) -> np.ndarray:
        return self.x_lagged[:, 0:3]



def weak_sigmas(layout: StateLayout) -> np.ndarray:
    """1-sigma of the weak start prior: 100 m, 30 m/s, 1e4 m per clock bias, 1e3 m/s drift."""
    s = [100.0] * 3 + ([30.0] * 3 if layout.velocity else []) + [1e4] * layout.n_sys
    s += [1e3] if layout.drift else []
    return np.asarray(s + [1.0] * len(layout.extra))


def _predict_state(x_prev: np.ndarray, layout: StateLayout, dt: float) -> np.ndarray:
    """Constant-velocity / clock-drift prediction of the next state (the warm start of a new epoch)."""
    x = x_prev.copy()
    if layout.velocity:
        x[0:3] += dt * x_prev[layout.vel]
    if layout.drift:
        x[layout.bias] += dt * x_prev[layout.i_drift]
    return x


def marginalize_oldest(G_full: FactorGraph, first: int, x2: np.ndarray, prior):
    """Schur complement: fold epoch `first` into a Gaussian prior on epoch first + 1.

    The factors touching the old state (its prior, its measurements, the motion and clock factors
    to the next state) are linearized at the current estimate x2 (2, nx): with H = J^T J and
    g = J^T r split into old (o) and next (n) blocks,
        Lambda = H_nn - H_no H_oo^{-1} H_on,   b = g_n - H_no H_oo^{-1} g_o,
    the prior on x_n is N(mean = x_n - Lambda^{-1} b, Sigma = Lambda^{-1}). Robust factors enter
    with their IRLS weights at x2."""
    G = G_full.window(first, first + 1, touching_first_only=True)
    if prior is not None:
        G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
    nx = G.nx
    if not G.kinds:  # nothing to fold: the next state gets no information from the old one
        return None
    G.finalize(check_connected=False)
    x = x2.ravel()
    if G.robust:
        G.update_weights(x)
    J = G.jacobian(x)
    J = J.toarray() if sp.issparse(J) else J
    r = G.residual(x)
    H, g = J.T @ J, J.T @ r
    Hoo, Hon, Hnn = H[:nx, :nx], H[:nx, nx:], H[nx:, nx:]
    Hoo = Hoo + 1e-12 * max(np.trace(Hoo), 1.0) / nx * np.eye(nx)
    K = np.linalg.solve(Hoo, np.column_stack([Hon, g[:nx]]))
    Lam = Hnn - Hon.T @ K[:, :nx]
    b = g[nx:] - Hon.T @ K[:, nx]
    Lam = 0.5 * (Lam + Lam.T) + 1e-12 * max(np.trace(Lam), 1.0) / nx * np.eye(nx)
    Sigma = np.linalg.inv(Lam)
    Sigma = 0.5 * (Sigma + Sigma.T)
    return x2[1] - Sigma @ b, Sigma


def _summary(not_conv: list, N: int, first: int, max_iter: int) -> tuple:
    """(status, message) of a run from the (epoch, status) of the windows that did not converge;
    the windows ran from epoch `first` (the first solvable one) to N - 1."""
    if first == N:
        return Status.TOO_FEW_MEASUREMENTS, (f"no epoch of the {N} can be solved on its own (too few "
                                             "satellites) and no prior was given: no estimate")
    late = (f"; no estimate before epoch {first}, the first that WLS can solve on its own (the EKF starts "
            "there too)") if first else ""
    if not not_conv:
        return Status.CONVERGED, f"every one of the {N - first} windows converged{late}"
    status = not_conv[0][1]
    return status, (f"not converged ({status.value}): {len(not_conv)} of {N - first} windows stopped without "
                    f"meeting the tolerances (first at epoch {not_conv[0][0]}; max_iter={max_iter}){late}")


def slide(G_full: FactorGraph, Xw: np.ndarray, x_new: np.ndarray, window: int, start: int, prior,
          marginalize: bool = True) -> tuple:
    """Append the new epoch's warm start x_new to the window's states Xw; when that makes the window
    longer than `window`, the oldest epoch leaves: folded into the prior on the next one
    (marginalize_oldest) or dropped. Returns (Xw, start, prior, left): left is the state that left
    (None if none), start the window's first epoch."""
    Xw, left = np.vstack([Xw, x_new]), None
    if Xw.shape[0] > window:
        left = Xw[0]
        if marginalize:
            prior = marginalize_oldest(G_full, start, Xw[0:2], prior)
        start, Xw = start + 1, Xw[1:]
    return Xw, start, prior, left


summarize_windows = _summary
"""(status, message) of a sliding-window run, for every window solver of the kit."""


def _start(meas, prior, nx: int) -> tuple:
    """(prior checked, first epoch): with a prior the window starts at epoch 0; without one at the
    first epoch that epoch-wise WLS can solve (N if none), as the EKF starts from its first fix."""
    if prior is not None:
        return (as_array("prior mean", prior[0], shape=(nx,)), as_array("prior Sigma", prior[1], shape=(nx, nx))), 0
    return None, gnss.first_solvable_epoch(meas)


def _solve_window(G, Xw, x_start, layout, has_prior: bool, robust_start: str, kw: dict):
    """Solve one window. robust_start 'warm': IRLS from the warm start Xw (the previous window's
    solution and the prediction); 'l2': first the window without kernels, then IRLS from there, so
    the first weights come from the window's own least-squares residuals (as the batch does).
    A window whose first epochs do not observe every state (too few satellites) and that has no
    marginal prior yet gets a weak prior around the initial guess, as a filter starts from x0, P0."""
    for attempt in (0, 1):
        try:
            x = Xw
            if robust_start == "l2" and G.robust:
                x = solve(G.without_kernels(), Xw, covariance=False, **kw).x
            return solve(G, x, **kw)
        except FgoError:
            if has_prior or attempt:
                raise
            G.add_prior(0, "all", x_start, np.diag(weak_sigmas(layout) ** 2), name="weak start prior")


def sliding_window(meas: gnss.GnssMeasurements, window: int, config: GnssFgoConfig | None = None, *,
                   method: str = "gn", max_iter: int = 20, x0=None, marginalize: bool = True,
                   prior=None, rtol: float = 1e-7, check_jacobian: bool = True,
                   robust_start: str = "warm") -> SlidingWindowResult:
    """Causal sliding-window FGO: at each epoch k solve the graph of epochs k-window+1 .. k.

    The factors are those of the batch graph (build_gnss_graph), cut to the window. Warm start:
    the previous window's solution, the new epoch predicted by the motion model.
    Marginalization (marginalize=True, the default): when an epoch leaves the window, the factors
    touching it are folded into a Gaussian prior on the next epoch by the Schur complement,
    linearized at the current estimate. Why: dropping old epochs outright would forget all past
    information (window 1 would be WLS); with marginalization the window keeps it in summary form,
    window 1 with one Gauss-Newton step is the EKF and window 1 iterated the iterated EKF, and a
    window covering all epochs is the batch solution. The price: the marginalized factors keep
    the linearization of the moment they left (no later relinearization, as in any filter).
    max_iter=1: one GN step per window (the EKF-like estimate).
    check_jacobian: compare the graph's Jacobian with central differences once, at the start
    (solve.check_graph_jacobian): a factor with a wrong Jacobian raises optim.JacobianError.
    rtol: relative cost decrease that ends the iterations of one window.
    prior: optional (mean (nx,), Sigma (nx, nx)) on the first epoch, like an EKF's x0, P0. Without
    one, the window starts at the first epoch that WLS can solve on its own, as the EKF starts from
    its first WLS fix (the epochs before have no estimate: NaN); a first window that still does not
    observe every state (a constellation unseen, window 1 without Doppler) gets a weak prior
    around the initial guess (100 m, 30 m/s, 1e4 m, 1e3 m/s).
    robust_start: where each window's IRLS starts (see _solve_window): 'warm' (default) from the
    warm start, 'l2' from the window's own least-squares solution.
    """
    config = config or GnssFgoConfig()
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or int(window) < 1:
        raise ValueError(f"window must be a whole number of epochs >= 1, got {window!r}")
    W = int(window)
    if robust_start not in ("warm", "l2"):
        raise ValueError(f"robust_start must be 'warm' or 'l2', got {robust_start!r}")
    G_full, X_init = build_gnss_graph(meas, config, x0=x0)
    if check_jacobian:
        check_graph_jacobian(G_full, X_init)   # once, on the whole graph: every window's factors are its
    layout = G_full.layout
    N, nx = meas.n_epochs, layout.nx
    bias_idx = layout.indices("bias")
    jumps = set(int(k) for kind in G_full.kinds if kind.name == "clock drift" for k in kind.epochs)
    prior, first = _start(meas, prior, nx)
    out, lagged, Sig = np.full((N, nx), np.nan), np.full((N, nx), np.nan), np.full((N, nx, nx), np.nan)
    iters, not_conv, start = np.zeros(N, np.int64), [], first
    Xw = X_init[first:first + 1].copy()
    last = None
    seen_rows = np.isfinite(meas.pr_m)
    for k in range(first, N):
        if k > first:
            x_new = _predict_state(Xw[-1], layout, meas.t_s[k] - meas.t_s[k - 1])
            if (k - 1) in jumps:
                x_new[bias_idx] = X_init[k, bias_idx]
            Xw, start, prior, left = slide(G_full, Xw, x_new, W, start, prior, marginalize)
            if left is not None:  # the oldest epoch left the window
                lagged[start - 1] = left
        G = G_full.window(start, k)
        if prior is not None:
            G.add_prior(0, "all", prior[0], prior[1], name="marginal prior")
        else:  # a constellation not seen yet in this window: a weak prior keeps its bias defined
            rows = seen_rows & (meas.epoch >= start) & (meas.epoch <= k)
            unseen = ~np.isin(np.asarray(layout.systems), meas.system[rows])
            if unseen.any():
                G.add_prior(0, bias_idx[unseen], Xw[0, bias_idx[unseen]], 1e6, name="weak clock prior")
        res = _solve_window(G, Xw, X_init[start], layout, prior is not None, robust_start,
                            dict(method=method, max_iter=max_iter, rtol=rtol, check_jacobian=False))
        Xw = res.x.copy()
        out[k], Sig[k], iters[k], last = Xw[-1], res.cov, res.iterations, res
        if res.status != Status.CONVERGED:
            not_conv.append((k, res.status))
    lagged[start:] = Xw
    status, msg = _summary(not_conv, N, first, max_iter)
    return SlidingWindowResult(x=out, layout=layout, cov=Sig, iterations=iters, window=W, x_lagged=lagged,
                               last=last, converged=status is Status.CONVERGED, status=status, message=msg)
