"""Solving a factor graph: Gauss-Newton / Levenberg-Marquardt on the banded normal equations, and
IRLS then Newton for robust kernels (course_lib.fgo, floor 2b). Derived in
notebooks/12_factor_graphs.ipynb.

Without kernels the graph is handed to course_lib.optim (gauss_newton or levenberg_marquardt) with
the graph's banded linear solver plugged in. With kernels: iteratively reweighted least squares on
the graph itself, the weights w = rho'(u)/u fixed during one step and recomputed at the new
estimate (as GTSAM's robust noise models do), so each step solves a weighted least-squares
problem whose fixed point is a stationary point of the robust cost; once the weights settle (at
most 1 % of the factors cross their kernel's width k in a step) Newton steps on the kernels' exact
curvature rho''(u), which converge quadratically where IRLS converges linearly. Each step costs
one evaluation of the factor kinds, one banded assembly and one banded Cholesky; the step test's
scaling D is the band's diagonal. Either way `converged` means what it means in course_lib.optim:
the step test on the model step about to be taken (||D dx|| <= xtol ||D x||) or the gradient test
(cosine max_j |g_j| / (D_j ||W^1/2 r||) <= gtol) holds at x, with the gradient of the robust cost.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .. import optim
from .._validate import as_array
from .layout import FgoError, StateLayout, StateViews
from .normal import band_sum

__all__ = ["FgoResult", "solve", "check_graph_jacobian"]

Status = optim.Status


@dataclass
class FgoResult(StateViews):
    """x (N, nx) state of every epoch; cov (nx, nx): covariance of the newest state (also as
    Sigma_newest; None with covariance=False); cost: the robust cost e(x); converged / status /
    message: as course_lib.optim (first-order optimality of the robust cost at x), message naming
    the rule and the gradient norm reached; iterations: GN/LM steps; history: one
    optim.IterRecord per accepted step (x0 first, costs robust); costs: e(x) after each step;
    weights: final IRLS weights per kind; optim: the course_lib.optim result (None with robust
    kernels, solved here); graph: the graph solved (solve_gnss sets it)."""

    x: np.ndarray
    layout: StateLayout
    cost: float
    iterations: int
    converged: bool
    message: str
    weights: dict = field(default_factory=dict)
    costs: list = field(default_factory=list)
    optim: object = None
    cov: np.ndarray | None = None
    status: Status = Status.MAX_ITER
    history: list = field(default_factory=list)
    grad_norm: float = float("nan")
    graph: object = None

    @property
    def Sigma_newest(self):
        """Covariance of the newest state (the same array as cov)."""
        return self.cov


def _optim_kwargs(fn) -> dict:
    """check_jacobian=False where optim knows it (fgo checks the graph's Jacobian itself, once)."""
    return {"check_jacobian": False} if "check_jacobian" in inspect.signature(fn).parameters else {}


def check_graph_jacobian(graph, x, *, directions: int = 4):
    """Raise optim.JacobianError when the graph's Jacobian disagrees with central differences of its
    residual at x (course_lib.optim.check_jacobian, `directions` random directional probes: cheap
    at any size). Returns the check (None where optim has no check_jacobian)."""
    check = getattr(optim, "check_jacobian", None)
    if check is None:
        return None
    graph.finalize()
    x = np.asarray(x, float).ravel()
    if graph.n <= 200:
        return check(graph.residual, graph.jacobian, x)
    return check(graph.residual, graph.jacobian, x, directions=directions)


def solve(graph, x0, *, method: str = "lm", max_iter: int = 50, tol: float = 1e-12,
          rtol: float = 1e-12, xtol: float = 1e-10, gtol: float = 1e-10, irls_max_iter: int = 100,
          covariance: bool = True, tau: float = 1e-10, check_jacobian: bool = True,
          line_search: bool = False) -> FgoResult:
    """Minimise the graph's cost from x0 (N, nx) or (N * nx,) by LM ('lm') or Gauss-Newton ('gn').

    Without robust kernels: one call of course_lib.optim with the banded linear solver. With
    kernels: IRLS steps (weights from the current estimate), then Newton steps on the kernels'
    curvature once the weights settle (module docstring), until the step test (xtol) or the
    gradient test (gtol) holds; a cost that changes by at most rtol relative (or tol absolute)
    while the step stops shrinking ends the run as STALLED. max_iter (and irls_max_iter) bound
    the number of steps; max_iter=1 gives the one-iteration estimate.
    LM damps with D = I and mu0 = tau max(diag(J^T J)) (optim's rule): a small tau starts near the
    Gauss-Newton step, which a good initial guess (WLS) deserves; failed steps raise mu (with
    kernels: only a step that does not lower the robust cost is damped; 'gn' takes it as it is).
    check_jacobian: compare the graph's Jacobian with central differences at x0 first
    (check_graph_jacobian), so a factor with a wrong Jacobian raises optim.JacobianError.
    line_search (robust kernels only): extend each IRLS step dx to the best of x + a dx,
    a = 1, 2, 4, ... by the robust cost (IRLS converges linearly, and its steps fall short by a
    steady factor; the longer step is taken only when it lowers the cost).
    """
    if method not in ("lm", "gn"):
        raise ValueError(f"method must be 'lm' (Levenberg-Marquardt) or 'gn' (Gauss-Newton), got {method!r}")
    graph.finalize()
    x = as_array("x0", x0, finite=False).ravel().copy()
    if x.size != graph.n:
        raise ValueError(f"x0 must have N * nx = {graph.N} * {graph.nx} = {graph.n} entries, got {x.size}")
    if not np.all(np.isfinite(x)):
        j = int(np.argmax(~np.isfinite(x)))
        raise ValueError(f"x0 is NaN at state '{graph.layout.names[j % graph.nx]}' of epoch {j // graph.nx}")
    graph.reset_weights()
    if check_jacobian:
        check_graph_jacobian(graph, x)
    if graph.robust:
        x, iters, costs, history, status, message, gnorm = _irls(graph, x, method, max_iter, irls_max_iter, tol,
                                                                 rtol, xtol, gtol, line_search, tau)
        res, converged, weights = None, status == Status.CONVERGED, graph.weights_at(x)
    else:
        ab0 = graph.information_banded(x)
        try:  # an unobservable state is reported by name before iterating
            sla.cholesky_banded(ab0, lower=False, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise FgoError(graph.explain_singular(exc)) from None
        kw = dict(tol=tol, rtol=rtol, xtol=xtol, gtol=gtol, linear_solver=graph.linear_solver)
        fn = optim.gauss_newton if method == "gn" else optim.levenberg_marquardt
        kw.update(_optim_kwargs(fn))
        if method == "lm":
            kw.update(scaling=False, mu0=float(tau * ab0[graph.u].max()))
        res = fn(graph.residual, graph.jacobian, x, max_iter=max_iter, **kw)
        _raise_if_singular(res)
        x = res.x
        costs = [float(c) for c in res.costs]
        history = [h for h in res.history if h.accepted]
        iters, converged, message, weights = res.iterations, res.converged, res.message, {}
        status = getattr(res, "status", Status.CONVERGED if converged else Status.MAX_ITER)
        gnorm = float(np.max(np.abs(graph.gradient(x)), initial=0.0))
    Sigma = graph.marginal_covariance(x, -1) if covariance else None
    return FgoResult(x=x.reshape(graph.N, graph.nx), layout=graph.layout, cost=graph.cost(x), iterations=iters,
                     converged=bool(converged), message=message, weights=weights, costs=costs, optim=res, cov=Sigma,
                     status=status, history=history, grad_norm=gnorm)


class _Robust:
    """The robust cost of a graph at one x, from one evaluation of its kinds: e, the IRLS weights,
    the gradient g = J^T W r and the pieces of the banded (IRLS or Newton) normal matrix."""

    def __init__(self, graph, x):
        self.x = x
        self.ev = [k.evaluate(x) for k in graph.kinds]
        self.w, self.c_newton, self.regime, e, wr = [], [], [], 0.0, []
        for k, (r, _) in zip(graph.kinds, self.ev):
            if k.loss is None:
                self.w.append(None)
                self.c_newton.append(None)
                e += 0.5 * float(r @ r)
                wr.append(r)
                continue
            u = k.factor_norms(r)
            w = k.loss.weight(u)
            e += float(np.sum(k.loss.rho(u)))
            w_rows = np.repeat(w, k.dim) if k.dim > 1 else w
            self.w.append(w_rows)
            # Newton: the kernel's exact curvature rho''(u) on scalar factors (on vector ones the
            # IRLS weight, whose curvature matrix is not a row weight)
            self.c_newton.append(k.loss.dpsi(u) if k.dim == 1 else w_rows)
            self.regime.append(u > k.loss.k)
            wr.append(r * w_rows)
        self.cost = e if np.isfinite(e) else np.inf
        data = np.concatenate([(v * c[:, None]).ravel() for (_, v), c in zip(self.ev, wr)])
        self.g = np.bincount(graph._indices, data, minlength=graph.n)
        self.rw2 = float(sum(float(c @ r) for (r, _), c in zip(self.ev, wr)))   # ||W^1/2 r||^2

    def band(self, graph, newton: bool, clamp: bool = False) -> np.ndarray:
        """J^T C J in upper banded storage (u + 1, n), C the IRLS weights or (newton) rho''
        (clamp: its positive part, the curvature of the factors where the kernel redescends left out)."""
        coefs = self.c_newton if newton else self.w
        if clamp:
            coefs = [None if c is None else np.maximum(c, 0.0) for c in coefs]
        return band_sum(graph._ab_const, graph._plans, [v for _, v in self.ev], coefs).reshape(graph.u + 1, graph.n)

    def diag(self, graph) -> np.ndarray:
        """diag(J^T W J) (n,), the squared column norms of the weighted Jacobian (the step test's D^2)."""
        data = np.concatenate([(v * v if c is None else v * v * c[:, None]).ravel() for (_, v), c in zip(self.ev, self.w)])
        return np.bincount(graph._indices, data, minlength=graph.n)


def _factor_solve(ab, g, mu=0.0):
    """dx = -(A + diag(mu))^{-1} g by banded Cholesky (mu a number or (n,)), or None where that
    matrix is not positive definite."""
    if np.any(mu):
        ab = ab.copy()
        ab[-1] += mu
    try:
        cb = sla.cholesky_banded(ab, lower=False, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    dx = sla.cho_solve_banded((cb, False), -g, check_finite=False)
    return dx if np.all(np.isfinite(dx)) else None


def _measures(S: _Robust, D2, x, dx):
    """(gradient cosine max_j |g_j| / (D_j ||W^1/2 r||), relative scaled step ||D dx|| / ||D x||)."""
    D = np.sqrt(D2)
    rn = np.sqrt(max(S.rw2, 0.0))
    live = D > 0
    cos = 0.0 if rn == 0 or not live.any() else float(np.max(np.abs(S.g[live]) / (D[live] * rn)))
    num, den = float(np.linalg.norm(D * dx)), float(np.linalg.norm(D * x))
    return cos, 0.0 if num == 0 else (num / den if den > 0 else np.inf)


def _model_step(graph, S: _Robust, newton: bool, first: bool):
    """(dx, D^2, kind of step): the Newton step on the kernels' curvature rho''(u) where that system is
    positive definite; else, where a redescending kernel (rho'' < 0 beyond k) leaves it indefinite,
    the Newton step with rho'' clamped at 0; else the IRLS step (the Gauss-Newton step of the
    reweighted problem). D^2 = diag(J^T W J), the squared column norms of the weighted Jacobian."""
    if newton:
        dx = _factor_solve(S.band(graph, True), S.g)
        if dx is not None:
            return dx, S.diag(graph), "Newton"
        if any(c is not None and c.min(initial=0.0) < 0 for c in S.c_newton):
            dx = _factor_solve(S.band(graph, True, clamp=True), S.g)
            if dx is not None:
                return dx, S.diag(graph), "Newton (rho'' clamped at 0)"
    ab = S.band(graph, False)
    dx = _factor_solve(ab, S.g)
    if dx is None:  # an unobservable state, named (at x0 this is the check before iterating)
        try:
            sla.cholesky_banded(ab, lower=False, check_finite=False)
            msg = "the reweighted normal matrix gives a non-finite step"
        except np.linalg.LinAlgError as exc:
            msg = graph.explain_singular(exc)
        raise FgoError(msg if first else f"{msg} (after the reweighting)")
    return dx, ab[-1].copy(), "IRLS"


def _irls(graph, x, method, max_iter, irls_max_iter, tol, rtol, xtol, gtol, line_search=False, tau=1e-10):
    """Robust kernels: IRLS on the graph's banded normal equations, then Newton steps on the
    kernels' exact curvature once the weights settle (no factor crosses its kernel's width k
    between two steps), falling back to IRLS where that system is not positive definite or a
    Newton step does not lower the robust cost. Stopping rules as course_lib.optim's: converged
    when the step test on the model step about to be taken (||D dx|| <= xtol ||D x||, D the
    column norms of the weighted Jacobian, the band's diagonal) or the gradient test (cosine
    <= gtol) holds at x. Returns (x, steps, costs, history, status, message, ||g||_inf)."""
    S = _Robust(graph, x)
    history = [optim.IterRecord(x.copy(), S.cost, 0.0, _ginf(S.g))]
    costs, newton, k = [S.cost], False, 0
    limit = min(max_iter, irls_max_iter)
    rel_prev, flat, mu = np.inf, False, None
    while True:
        dx, D2, kind = _model_step(graph, S, newton, k == 0)
        cos, rel = _measures(S, D2, x, dx)
        test = cos <= gtol or rel <= xtol
        if test and rel <= xtol:                 # the last, tiny step brings x closer still
            T = _Robust(graph, x + dx)
            if T.cost <= S.cost * (1.0 + 1e-10) if method == "gn" else T.cost < S.cost:
                k, x, S = k + 1, x + dx, T
                _record(history, costs, S, dx, mu)
        if test:
            why = (f"gradient test (cosine {cos:.2g} <= gtol)" if cos <= gtol
                   else f"step test ({kind} step {rel:.2g} of ||D x|| <= xtol)")
            return _robust_stop(graph, S, history, costs, k, Status.CONVERGED, why, cos, rel)
        if k >= limit:
            which = f"max_iter={max_iter}" if max_iter <= irls_max_iter else f"irls_max_iter={irls_max_iter}"
            return _robust_stop(graph, S, history, costs, k, Status.MAX_ITER, f"stopped after {which} steps", cos, rel)
        if flat and rel >= rel_prev:
            return _robust_stop(graph, S, history, costs, k, Status.STALLED, f"the robust cost changed by at most "
                                f"rtol={rtol:g} relative and the step stopped shrinking", cos, rel)
        T = _Robust(graph, x + dx)
        retreat = kind.startswith("Newton") and not T.cost < S.cost
        if retreat:                                  # back to IRLS until the weights settle again
            dx, _, kind = _model_step(graph, S, False, False)
            T = _Robust(graph, x + dx)
        if not T.cost < S.cost and method == "lm":
            T, dx, mu = _damped(graph, S, D2, tau, mu)
            if T is None:
                return _robust_stop(graph, S, history, costs, k, Status.STALLED,
                                    "no damped step decreases the robust cost", cos, rel)
        elif line_search and kind != "Newton":   # IRLS steps fall short (and clamped ones)
            T, dx = _extend(graph, S, dx, T)
        flat = abs(S.cost - T.cost) <= max(tol, max(rtol, 8 * _EPS) * S.cost)
        newton = not retreat and _settled(S, T)
        rel_prev = rel
        k, x, S = k + 1, x + dx, T
        _record(history, costs, S, dx, mu)


_EPS = np.finfo(float).eps
SETTLED = 0.01
"""The weights have settled when at most this fraction of the robust factors crossed their kernel's
width k in the last step: from then on Newton steps on the kernels' curvature."""


def _settled(S, T) -> bool:
    flips = sum(int(np.count_nonzero(a != b)) for a, b in zip(S.regime, T.regime))
    return flips <= SETTLED * sum(a.size for a in S.regime)


def _ginf(g) -> float:
    return float(np.max(np.abs(g), initial=0.0))


def _record(history, costs, S, dx, mu):
    costs.append(S.cost)
    history.append(optim.IterRecord(S.x.copy(), S.cost, float(np.linalg.norm(dx)), _ginf(S.g), mu))


def _damped(graph, S, D2, tau, mu, trials: int = 30):
    """Levenberg-Marquardt on the IRLS system: (A + mu I) dx = -g with mu raised (from tau max D^2)
    until the robust cost falls. Returns (state at x + dx, dx, mu) or (None, None, mu)."""
    ab = S.band(graph, False)
    mu = float(tau * D2.max()) if mu is None else mu
    mu = max(mu, 1e-300)
    for _ in range(trials):
        mu *= 4.0
        dx = _factor_solve(ab, S.g, mu)
        if dx is None:
            continue
        T = _Robust(graph, S.x + dx)
        if T.cost < S.cost:
            return T, dx, mu / 16.0
    return None, None, mu


def _extend(graph, S, dx, T1):
    """The best of x + a dx for a = 1, 2, 4, ... by the robust cost (T1: the state at a = 1): IRLS
    converges linearly and its steps fall short by a steady factor; a longer step is taken only
    when it lowers the cost. Returns (state, step)."""
    best, a = T1, 1.0
    while a < 64.0:
        T = _Robust(graph, S.x + 2.0 * a * dx)
        if not T.cost < best.cost:
            break
        best, a = T, 2.0 * a
    return best, a * dx


def _robust_stop(graph, S, history, costs, k, status, why, cos=float("nan"), rel=float("nan")):
    gnorm = _ginf(S.g)
    measures = f"gradient cosine {cos:.2g}, relative step {rel:.2g}, ||grad e||_inf = {gnorm:.3g}"
    msg = (f"{why}; {measures}" if status == Status.CONVERGED
           else f"not converged ({status.value}): {why}; reached {measures}")
    graph._cache_x, graph._cache, graph._last_J = S.x.copy(), S.ev, None   # the graph's own evaluation at x
    graph.update_weights(S.x)                  # leave the graph weighted at x (covariance, windows)
    return S.x, k, costs, history, status, msg, gnorm


def _raise_if_singular(res):
    if not res.converged and ("singular" in res.message or getattr(res, "status", None) == Status.SINGULAR):
        raise FgoError(res.message)
