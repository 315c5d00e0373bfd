"""RTK-FGO over a sliding window: the factor graph of course_lib.rtk.fgo over the last `window`
epochs, the older ones marginalized into a Gaussian prior (Schur complement).

At epoch k the window holds the states X_{k0..k} and the SD ambiguities of the arcs seen in it
(one variable per arc, as in the batch). It is solved by Gauss-Newton (a few iterations, warm
started), the newest state is reported and fixed as in the batch. When the window is full the
oldest state X_{k0} is marginalized: the factors that touch it (the prior, its motion factor,
its DD factors), linearized at the current estimate, give the information
[[H_aa, H_ab], [H_ba, H_bb]] over (X_{k0}; the rest) and the new prior is

    Lambda' = H_bb - H_ba H_aa^{-1} H_ab,   eta' = g_b - H_ba H_aa^{-1} g_a,

i.e. cost 0.5 ||L'^T (v - mu')||^2 with mu' = v_hat - Lambda'^{-1} eta'. Ambiguities of arcs
that left the window are marginalized out of the prior the same way. Linear-Gaussian and with
window = all epochs, this is the batch solution at the last epoch.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .. import optim, robust
from ..kalman import white_acceleration_q
from ..optim import Status
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fgo import arcs_of, lock_counts
from .fixing import ar_eligible, dd_observation, fix_epoch, robust_sd_weights
from .measurements import RtkMeasurements, dd_code_position, single_difference

__all__ = ["rtk_fgo_window"]


def _schur(H, g, drop):
    """Marginalize the variables `drop` (bool mask) out of the quadratic 0.5 d^T H d + g^T d."""
    a, b = drop, ~drop
    Haa = H[np.ix_(a, a)]
    Hba = H[np.ix_(b, a)]
    G = np.linalg.solve(Haa + 1e-12 * np.eye(Haa.shape[0]), Hba.T).T
    return H[np.ix_(b, b)] - G @ Hba.T, g[b] - G @ g[a]


class _Window:
    def __init__(self, meas, cfg, use, arc, S_acc):
        self.m, self.cfg, self.use, self.arc, self.S_acc = meas, cfg, use, arc, S_acc
        self.loss = cfg.loss_fn
        self.k0 = None
        self.X = {}          # epoch -> state (6,)
        self.a = {}          # arc -> SD ambiguity
        self.prior_vars = []  # ("x", k) or ("a", j), in prior order
        self.prior_mu = np.zeros(0)
        self.prior_L = np.zeros((0, 0))  # cost 0.5 ||prior_L^T (v - mu)||^2

    def columns(self, epochs):
        cols, n = {}, 0
        for k in epochs:
            cols[("x", k)] = n
            n += 6
        arcs = sorted({int(j) for k in epochs for j in self.arc[k][self.use[k]]} |
                      {v[1] for v in self.prior_vars if v[0] == "a"})
        for j in arcs:
            cols[("a", j)] = n
            n += 1
        return cols, n

    def _value(self, v):
        return self.X[v[1]] if v[0] == "x" else np.array([self.a[v[1]]])

    def values(self, cols, n):
        """The window's variables as one vector, in column order."""
        v = np.empty(n)
        for key, c in cols.items():
            v[c:c + (6 if key[0] == "x" else 1)] = self._value(key)
        return v

    def rows(self, epochs, cols, n, *, only_touching=None, loss=None):
        """Whitened rows (A, r) of the factors in the window (or only those touching epoch
        `only_touching`), linearized at the current values; the measurement rows reweighted by the
        kernel (IRLS), or by `loss` when given."""
        loss = self.loss if loss is None else loss
        A, r = [], []
        m, cfg = self.m, self.cfg
        if self.prior_mu.size and (only_touching is None or ("x", only_touching) in self.prior_vars):
            v = np.concatenate([self._value(p) for p in self.prior_vars])
            idx = np.concatenate([cols[p] + np.arange(6 if p[0] == "x" else 1) for p in self.prior_vars])
            Ap = np.zeros((self.prior_L.shape[1], n))
            Ap[:, idx] = self.prior_L.T
            A.append(Ap)
            r.append(self.prior_L.T @ (v - self.prior_mu))
        t = m.t_s
        for k in epochs:
            if k - 1 in epochs and (only_touching is None or only_touching in (k - 1, k)):
                dt = t[k] - t[k - 1]
                F = np.eye(6)
                F[0:3, 3:6] = np.eye(3) * dt
                W = np.linalg.inv(np.linalg.cholesky(white_acceleration_q(dt, self.S_acc)))
                Am = np.zeros((6, n))
                Am[:, cols[("x", k - 1)]:cols[("x", k - 1)] + 6] = -W @ F
                Am[:, cols[("x", k)]:cols[("x", k)] + 6] = W
                A.append(Am)
                r.append(W @ (self.X[k] - F @ self.X[k - 1]))
            if only_touching is not None and k != only_touching:
                continue
            idx = np.flatnonzero(self.use[k])
            if idx.size < 4:
                continue
            arcs = self.arc[k, idx]
            obs = dd_observation(m, k, idx, self.X[k][:3], np.array([self.a[j] for j in arcs]),
                                 sigma_phase_m=cfg.sigma_phase_m, sigma_pr_m=cfg.sigma_pr_m)
            if obs.n_dd < 3:
                continue
            R_w = obs.R if loss.name == "L2" else robust_sd_weights(obs, loss)[0]
            W = np.linalg.inv(np.linalg.cholesky(R_w))
            rk = W @ obs.r
            Ak = np.zeros((rk.size, n))
            Ak[:, cols[("x", k)]:cols[("x", k)] + 3] = W @ obs.J_pos
            Ak[:, [cols[("a", int(j))] for j in arcs]] = W @ obs.J_amb
            A.append(Ak)
            r.append(rk)
        return np.vstack(A), np.concatenate(r)

    def add_arc(self, j: int, k: int, s: int) -> None:
        """A new arc: its SD ambiguity from code minus phase, with the prior sigma_amb0_cyc (as the
        batch graph and the EKF; the DDs leave a common offset free)."""
        m = self.m
        self.a[j] = float(single_difference(m.phase_rover_cyc[k, s], m.phase_base_cyc[k, s])
                          - single_difference(m.pr_rover_m[k, s], m.pr_base_m[k, s]) / m.wavelength_m[s])
        self.prior_vars.append(("a", j))
        self.prior_mu = np.r_[self.prior_mu, self.a[j]]
        L = np.zeros((self.prior_L.shape[0] + 1,) * 2)
        L[:-1, :-1] = self.prior_L
        L[-1, -1] = 1.0 / self.cfg.sigma_amb0_cyc
        self.prior_L = L

    def check_jacobian(self, epochs):
        """The window's Jacobian against central differences of its residual (L2 rows), every
        column (course_lib.optim.check_jacobian): raises optim.JacobianError on a wrong factor."""
        cols, n = self.columns(epochs)
        v0 = self.values(cols, n)
        saved = dict(self.X), dict(self.a)

        def at(v):
            self.X, self.a = dict(saved[0]), dict(saved[1])
            self.apply(cols, v - v0)
            try:
                return self.rows(epochs, cols, n, loss=robust.L2())
            finally:
                self.X, self.a = dict(saved[0]), dict(saved[1])

        optim.check_jacobian(lambda v: at(v)[1], lambda v: at(v)[0], v0)

    def solve(self, epochs, iterations: int, tol: float):
        """Gauss-Newton on the window, at most `iterations` steps, with course_lib.optim's tests (the
        scaled step test ||D dx|| <= tol ||D x|| or the gradient cosine <= tol at the current
        values); returns the columns, (J^T J)^{-1} there, and whether a test held."""
        for it in range(iterations + 1):
            cols, n = self.columns(epochs)
            A, r = self.rows(epochs, cols, n)
            H = A.T @ A
            dx = np.linalg.solve(H, -A.T @ r)
            cos, rel, _ = optim.optimality(A, r, self.values(cols, n), dx)
            if cos <= tol or rel <= tol:
                if rel <= tol:  # a step at the rounding level of x: take it
                    self.apply(cols, dx)
                return cols, np.linalg.inv(H), True
            if it == iterations:
                return cols, np.linalg.inv(H), False
            self.apply(cols, dx)
        raise AssertionError("unreachable")

    def apply(self, cols, dx):
        for key, c in cols.items():
            if key[0] == "x":
                self.X[key[1]] = self.X[key[1]] + dx[c:c + 6]
            else:
                self.a[key[1]] += dx[c]

    def marginalize_oldest(self, epochs):
        """Schur-complement X_{k0} (and arcs no longer in the window) into the prior."""
        k0 = epochs[0]
        cols, n = self.columns(epochs)
        A, r = self.rows(epochs, cols, n, only_touching=k0)
        keys = [key for key in cols]
        touched = np.zeros(n, bool)
        touched[np.flatnonzero(np.any(A != 0.0, axis=0))] = True
        H, g = A.T @ A, A.T @ r
        rest = epochs[1:]
        alive = {int(j) for k in rest for j in self.arc[k][self.use[k]]}
        drop_key = lambda key: key == ("x", k0) or (key[0] == "a" and key[1] not in alive)
        sel = [key for key in keys if touched[cols[key]] or (key[0] == "a" and key in self.prior_vars)]
        idx = np.concatenate([cols[key] + np.arange(6 if key[0] == "x" else 1) for key in sel])
        H, g = H[np.ix_(idx, idx)], g[idx]
        drop = np.concatenate([np.full(6 if key[0] == "x" else 1, drop_key(key)) for key in sel])
        Hn, gn = _schur(H, g, drop)
        kept = [key for key in sel if not drop_key(key)]
        v = np.concatenate([self._value(key) for key in kept])
        Hn = 0.5 * (Hn + Hn.T) + 1e-9 * np.eye(Hn.shape[0])
        self.prior_mu = v - np.linalg.solve(Hn, gn)
        self.prior_L = np.linalg.cholesky(Hn)
        self.prior_vars = kept
        del self.X[k0]
        for key in sel:
            if key[0] == "a" and drop_key(key):
                self.a.pop(key[1], None)


def rtk_fgo_window(meas: RtkMeasurements, window: int = 10, config: RtkConfig | None = None, *,
                   iterations: int = 3, tol: float = 1e-10, check_jacobian: bool = True,
                   **overrides) -> RtkResult:
    """Sliding-window RTK factor graph (see the module docstring); window >= 2 epochs.

    Each window takes at most `iterations` Gauss-Newton steps, warm started, and counts as
    converged when course_lib.optim's scaled step or gradient test holds to `tol`; converged=True
    only when every window's did. check_jacobian: the first window of two epochs has its Jacobian
    compared with finite differences."""
    if int(window) < 2:
        raise ValueError(f"window must be at least 2 epochs, got {window!r}")
    optim.tolerances(tol)
    cfg = replace(config or RtkConfig(), **overrides)
    t_start = time.perf_counter()
    N = meas.n_epochs
    use, slips, arc, _ = arcs_of(meas, cfg)
    x = np.full((N, 6), np.nan)
    cov = np.full((N, 6, 6), np.nan)
    xf, covf = x.copy(), cov.copy()
    fixed, ratio = np.zeros(N, bool), np.full(N, np.nan)
    n_dd, n_fix = np.zeros(N, np.int64), np.zeros(N, np.int64)
    win, epochs, n_unconverged = None, [], 0
    status = np.full(N, "no solution", dtype=object)
    lock = lock_counts(arc)
    for k in range(N):
        idx = np.flatnonzero(use[k])
        if win is None:
            if idx.size < 4:
                continue
            p0 = dd_code_position(meas, k, idx)
            win = _Window(meas, cfg, use, arc, accel_psd_ecef(p0, cfg.accel_psd_h_m2ps3, cfg.accel_psd_v_m2ps3))
            win.X[k] = np.r_[p0, 0.0, 0.0, 0.0]
            win.prior_vars = [("x", k)]
            win.prior_mu = win.X[k].copy()
            win.prior_L = np.diag(1.0 / np.array([cfg.sigma_pos0_m] * 3 + [cfg.sigma_vel0_mps] * 3))
        else:
            dt = meas.t_s[k] - meas.t_s[epochs[-1]]
            prev = win.X[epochs[-1]]
            win.X[k] = np.r_[prev[:3] + dt * prev[3:], prev[3:]]
        epochs.append(k)
        for s in idx:
            if int(arc[k, s]) not in win.a:
                win.add_arc(int(arc[k, s]), k, s)
        if check_jacobian and len(epochs) == 2:
            win.check_jacobian(epochs)
        cols, C, done = win.solve(epochs, iterations, tol)
        n_unconverged += not done
        c = cols[("x", k)]
        xf[k], covf[k] = win.X[k], C[c:c + 6, c:c + 6]
        x[k], cov[k] = xf[k], covf[k]
        if idx.size >= 4:
            arcs = arc[k, idx]
            obs = dd_observation(meas, k, idx, win.X[k][:3], np.array([win.a[j] for j in arcs]),
                                 sigma_phase_m=cfg.sigma_phase_m, sigma_pr_m=cfg.sigma_pr_m, use_code=False)
            n_dd[k] = obs.n_dd
            ca = [cols[("a", int(j))] for j in arcs]
            fv, x[k], cov[k] = fix_epoch(obs, xf[k], covf[k], np.array([win.a[j] for j in arcs]), C[np.ix_(ca, ca)],
                                         C[c:c + 6][:, ca], cfg, ar_eligible(meas, k, idx, lock[k, idx], cfg))
            ratio[k], fixed[k], n_fix[k], status[k] = fv.ratio, fv.fixed, fv.n_fixed, fv.status
        if len(epochs) >= window:
            win.marginalize_oldest(epochs)
            epochs.pop(0)
    solved = np.isfinite(x[:, 0])
    if not solved.all():
        st = Status.TOO_FEW_MEASUREMENTS
        msg = f"{int((~solved).sum())} of {N} epochs without a solution (fewer than 4 common satellites)"
    elif n_unconverged:
        st = Status.MAX_ITER
        msg = (f"{n_unconverged} of {N} windows stopped after {iterations} Gauss-Newton steps without passing "
               f"the step or gradient test (tol={tol:g})")
    else:
        st = Status.CONVERGED
        msg = (f"every window converged: the scaled step or gradient test held to tol={tol:g} ({N} epochs, "
               f"window {window})")
    return RtkResult(meas.t_s, x, cov, xf, covf, fixed, ratio, n_dd, n_fix, slips, st == Status.CONVERGED,
                     st, msg, "fgo-window", None, None,
                     {**cfg.as_dict(), "mode": "sliding window", "window": int(window)},
                     time.perf_counter() - t_start, status.astype(str))
