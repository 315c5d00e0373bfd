"""Nonlinear least squares: gradient descent, Newton, Gauss-Newton, Levenberg-Marquardt (floor 1).

Derived in notebooks/03_gradient_descent.ipynb to notebooks/06_levenberg_marquardt.ipynb.

Every method minimises the cost of the lecture

    e(x) = 1/2 ||r(x)||^2,      gradient g(x) = J(x)^T r(x),

for a residual function ``residual(x) -> r (m,)`` with Jacobian ``jacobian(x) -> J (m, n)`` (a dense
array or a scipy.sparse matrix), r = h(x) - z and J = dr/dx = dh/dx. A weighted problem is passed
whitened: r = Sigma^{-1/2} (h(x) - z).

    gradient descent      x_{k+1} = x_k - alpha g(x_k)                        (fixed alpha or backtracking)
    Newton                x_{k+1} = x_k - (nabla^2 e)^{-1} g                   (exact or finite-difference Hessian)
    Gauss-Newton          (J^T J) dx = -J^T r,       x_{k+1} = x_k + dx        (nabla^2 e ~ J^T J)
    Levenberg-Marquardt   (J^T J + mu D) dx = -J^T r, mu adapted on success / failure (D = I, or
                          Marquardt's scaling D = diag(J^T J))

Stopping rules (the same in every solver of course_lib: optim, robust.irls, gnss.wls, fgo).
``converged=True`` means first-order optimality holds at the returned x, to the stated tolerance,
by one of two scale-free tests (D = diag of the column norms ||J_j||, Marquardt's scaling, so that
rescaling an unknown changes nothing):

  * step test: the full, undamped model step at x -- the Gauss-Newton step dx_GN = -(J^T J)^{-1} g
    (Newton: the Newton step) -- is small, ||D dx_GN|| <= xtol ||D x||. It estimates the distance
    to the minimum: x is correct to about xtol relative.
  * gradient test: the gradient is small relative to the residual, MINPACK's cosine
    max_j |J_j^T r| / (||J_j|| ||r||) <= gtol (zero iff r is orthogonal to every column of J).

``tol`` is the one convergence tolerance: it sets xtol and gtol unless those are given. A step
actually taken is never the test: after rejected trials Levenberg-Marquardt's damped step is short
although the minimum may be far, and a 1e-4-sized unknown beside a 500-sized one makes any unscaled
step look small (NIST's Misra1a). A small cost decrease is not the test either: ``rtol`` only stops
an iteration that has stalled (no step decreases the cost by more than rtol relative, and the
linear model promises no more), and that stop is ``converged=False`` unless a test holds. Every
stop without a test -- max_iter, a stall, a singular J^T J (rank-deficient: the minimum is not
unique), divergence -- returns ``converged=False``, a :class:`Status` and a message naming the rule
with the gradient reached. Non-convergence never raises.

Before iterating, every solver compares J at x0 with central differences of the residual
(``check_jacobian``: on by default up to 200 unknowns) and raises :class:`JacobianError` on a
mismatch, e.g. the opposite sign of r = z - h(x) with J = H. :func:`check_jacobian` is public.

All methods return one :class:`OptimResult` whose ``history`` (one :class:`IterRecord` per iterate,
starting with x0) feeds the plots.

Long because the four solvers, the result type and the stopping rules they share (a few small
helpers) belong together; the finite differences live in course_lib._derivatives.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._validate import as_array, as_vector
from ._derivatives import (CHECK_JACOBIAN_MAX_N, JacobianCheck, JacobianError, check_jacobian,  # noqa: F401
                           dense, diag_JtJ, numerical_hessian)

for _public in (JacobianCheck, JacobianError, check_jacobian, numerical_hessian):
    _public.__module__ = __name__  # documented and raised as course_lib.optim's

Residual = Callable[[np.ndarray], np.ndarray]
Jacobian = Callable[[np.ndarray], np.ndarray]
LinearSolver = Callable[[object, np.ndarray, float, np.ndarray], np.ndarray]

_EPS = np.finfo(float).eps


class Status(str, enum.Enum):
    """Why an iterative estimator stopped: the one status type of every result in course_lib.

    Only ``CONVERGED`` means first-order optimality holds at the returned x (to the stated
    tolerance); every other member is a stop without that guarantee, and its result says
    ``converged=False`` with a message naming the rule and the gradient norm reached.
    Compares equal to its string value (``Status.CONVERGED == "converged"``).
    """

    CONVERGED = "converged"
    MAX_ITER = "max_iter"
    STALLED = "stalled"
    SINGULAR = "singular"
    DIVERGED = "diverged"
    TOO_FEW_MEASUREMENTS = "too_few_measurements"
    BAD_INPUT = "bad_input"

    def __str__(self) -> str:
        return self.value


# ---- results -------------------------------------------------------------------------------------

@dataclass
class IterRecord:
    """One iterate: x_k, e(x_k), ||dx|| of the step that led here, ||g(x_k)||_inf, mu (LM only),
    and whether the step was accepted (rejected LM trials are recorded too)."""

    x: np.ndarray
    cost: float
    step_norm: float
    grad_norm: float
    mu: Optional[float] = None
    accepted: bool = True


@dataclass
class OptimResult:
    """x: final estimate; cost: e(x); converged (first-order optimality holds at x), status (a
    :class:`Status`) and a message naming the rule that stopped it; iterations: accepted steps;
    history: iterates (x0 first); n_fev / n_jev: evaluations; grad_cos / step_rel: the two
    convergence measures reached at x (gradient cosine, relative scaled Gauss-Newton step; NaN
    where not computed); cov: (J^T J)^{-1} at x, the covariance of x for whitened residuals
    (multiply by 2 cost / (m - n) otherwise)."""

    x: np.ndarray
    cost: float
    converged: bool
    iterations: int
    message: str
    method: str
    history: list = field(default_factory=list)
    n_fev: int = 0
    n_jev: int = 0
    status: Status = Status.MAX_ITER
    grad_cos: float = float("nan")
    step_rel: float = float("nan")
    jacobian_at_x: object = field(default=None, repr=False)

    @property
    def path(self) -> np.ndarray:
        """Accepted iterates as a (k + 1, n) array (for contour plots)."""
        return np.array([h.x for h in self.history if h.accepted])

    @property
    def costs(self) -> np.ndarray:
        return np.array([h.cost for h in self.history if h.accepted])

    @property
    def cov(self) -> np.ndarray:
        """(J^T J)^{-1} at x (n, n); inf on the diagonal of an unobservable (rank-deficient) problem."""
        J = self.jacobian_at_x
        n = self.x.size
        if J is None:
            return np.full((n, n), np.nan)
        if sp.issparse(J) and n > 5000:
            raise ValueError(f"cov of {n} unknowns would be a dense {n} x {n} matrix: compute the blocks "
                             "you need from J^T J (e.g. fgo's marginal_covariance)")
        Jd = dense(J)
        s = np.sqrt(diag_JtJ(Jd))
        if np.any(s == 0) or _scaled_rank(Jd) < n:
            return np.full((n, n), np.inf)
        _, sv, Vt = np.linalg.svd(Jd / s, full_matrices=False)
        W = Vt.T / sv
        return (W @ W.T) / np.outer(s, s)

    def __repr__(self) -> str:
        return (f"OptimResult(method={self.method!r}, converged={self.converged}, status={self.status.value!r}, "
                f"iterations={self.iterations}, cost={self.cost:.6g}, message={self.message!r})")


class _Problem:
    """Evaluates r and J with shape/NaN checks and counts the calls."""

    def __init__(self, residual: Residual, jacobian: Jacobian, x0, check=None):
        if not callable(residual) or not callable(jacobian):
            raise TypeError("residual and jacobian must be callables: residual(x) -> r (m,), jacobian(x) -> J (m, n)")
        self.residual_fn, self.jacobian_fn = residual, jacobian
        self.x0 = as_vector("x0", x0).copy()
        if self.x0.size == 0:
            raise ValueError("x0 must hold at least one unknown, got an empty array (shape (0,))")
        self.n = self.x0.size
        self.n_fev = self.n_jev = 0
        r0 = self.r(self.x0, check=True)
        self.m = r0.size
        self.r0 = r0
        if check is None:
            check = self.n <= CHECK_JACOBIAN_MAX_N
        if check:
            self.J(self.x0)  # shape and NaN errors first, with their own messages
            check_jacobian(residual, jacobian, self.x0)

    def r(self, x, check: bool = False) -> np.ndarray:
        self.n_fev += 1
        with np.errstate(over="ignore", invalid="ignore"):  # a trial step may overflow: it is rejected
            r = np.asarray(self.residual_fn(x), dtype=float)
        if r.ndim == 0:
            r = r.reshape(1)
        if r.ndim != 1:
            raise ValueError(f"residual(x) must return a vector (m,), got shape {r.shape}")
        if check and not np.all(np.isfinite(r)):
            raise ValueError(f"residual(x0) contains NaN or inf (first at index "
                             f"{int(np.argmax(~np.isfinite(r)))}); check x0 and the measurements")
        return r

    def J(self, x):
        self.n_jev += 1
        J = self.jacobian_fn(x)
        if sp.issparse(J):
            J = J.tocsr()
            data = J.data
        else:
            J = np.asarray(J, dtype=float)
            if J.ndim == 1 and self.n == 1:
                J = J.reshape(-1, 1)
            data = J
        if J.shape != (self.m, self.n):
            raise ValueError(f"jacobian(x) returned shape {J.shape}, expected (m, n) = ({self.m}, {self.n}) "
                             f"(m = len(residual(x)), n = len(x))")
        if not np.all(np.isfinite(data)):
            raise ValueError("jacobian(x) contains NaN or inf")
        return J


def _cost(r) -> float:
    with np.errstate(over="ignore", invalid="ignore"):
        e = 0.5 * float(r @ r)
    return e if np.isfinite(e) else np.inf


def _scaled_rank(J) -> int:
    """Numerical rank of J with unit columns (rank tolerance max(m, n) eps of the largest singular value)."""
    s = np.sqrt(diag_JtJ(J))
    if np.any(s == 0):
        return int(np.sum(s > 0))
    return int(np.linalg.matrix_rank(J / s))


def dense_damped_solve(J, r, mu: float, d: np.ndarray) -> np.ndarray:
    """Solve (J^T J + mu diag(d)) dx = -J^T r.

    Dense J: as the least-squares problem [J; sqrt(mu d)] dx ~ [-r; 0] by SVD with unit-norm columns
    (the same dx as the normal equations, without squaring the condition number). Sparse J: the
    normal equations with a sparse LU. Raises numpy.linalg.LinAlgError when the system is singular.
    """
    if sp.issparse(J):
        A = (J.T @ J).tocsc()
        if mu:
            A = A + sp.diags(mu * d)
        g = J.T @ r
        with np.errstate(all="ignore"):
            dx = spla.spsolve(A.tocsc(), -g)
        if not np.all(np.isfinite(dx)):
            raise np.linalg.LinAlgError("J^T J + mu D is singular")
        return np.asarray(dx)
    n = J.shape[1]
    s = np.sqrt(diag_JtJ(J))
    s[s == 0] = 1.0
    if mu:
        A = np.vstack([J / s, np.diag(np.sqrt(mu * d) / s)])
        b = np.concatenate([-r, np.zeros(n)])
    else:
        A, b = J / s, -r
    y, _, rank, sv = np.linalg.lstsq(A, b, rcond=None)
    if rank < n:
        raise np.linalg.LinAlgError(f"J has rank {rank} < {n} unknowns (condition number "
                                    f"{(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else np.inf:.3g})")
    return y / s


# ---- the convergence tests -------------------------------------------------------------------------

def optimality(J, r, x, dx=None) -> tuple[float, float, float]:
    """The convergence measures at x: (gradient cosine, relative scaled step, ||g||_inf).

    gradient cosine = max_j |J_j^T r| / (||J_j|| ||r||) (0 when r = 0); relative step =
    ||D dx|| / ||D x|| with D = diag(||J_j||) for the given full model step dx (NaN if None).
    """
    D = np.sqrt(diag_JtJ(J))
    g = np.asarray(J.T @ r).ravel()
    gnorm = float(np.max(np.abs(g))) if g.size else 0.0
    rn = float(np.linalg.norm(r))
    live = D > 0
    cos = 0.0 if rn == 0 or not np.any(live) else float(np.max(np.abs(g[live]) / (D[live] * rn)))
    if dx is None:
        return cos, float("nan"), gnorm
    num, den = float(np.linalg.norm(D * dx)), float(np.linalg.norm(D * x))
    rel = 0.0 if num == 0 else (num / den if den > 0 else np.inf)
    return cos, rel, gnorm


# Printed measures resolve no more than the problem does: a scale-free measure below this is rounding.
ROUNDING_FLOOR = 1e-10


def measure_text(name: str, value: float, tol_name: str, tol: float) -> str:
    """A convergence measure as a message prints it, the same on every CPU: "<= tol" where its test
    holds, "< 1e-10" below the rounding floor of a relative quantity, else the value to 2 digits."""
    if value <= tol:
        return f"{name} <= {tol_name}={tol:g}"
    if value < ROUNDING_FLOOR:
        return f"{name} < {ROUNDING_FLOOR:g} ({tol_name}={tol:g})"
    return f"{name} {value:.2g} ({tol_name}={tol:g})"


def _promise_text(v: float) -> str:
    return f"less than {ROUNDING_FLOOR:g}" if v < ROUNDING_FLOOR else f"at most {v:.2g}"


def _power_of_ten_above(v: float) -> str:
    return "0" if v == 0.0 else f"{10.0 ** np.ceil(np.log10(v)):.0e}"


def _gradient_bound(J, e, cos, gtol) -> Optional[float]:
    """The bound on ||g||_inf that the gradient cosine puts, from quantities that do not depend on
    rounding: |g_j| = cos_j ||J_j|| ||r|| <= gtol max_j ||J_j|| sqrt(2 e) where cos <= gtol."""
    if J is None or not np.isfinite(e) or not cos <= gtol:
        return None
    D = np.sqrt(diag_JtJ(J))
    return gtol * (float(np.max(D)) if D.size else 0.0) * float(np.sqrt(2.0 * e))


def tolerances(tol, xtol=None, gtol=None) -> tuple[float, float]:
    """(xtol, gtol) of the stopping rules: each is `tol` unless given; ValueError unless each is a
    non-negative number. Every solver of course_lib reads its tolerances through this."""
    xtol = tol if xtol is None else xtol
    gtol = tol if gtol is None else gtol
    for name, v in (("tol", tol), ("xtol", xtol), ("gtol", gtol)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a non-negative number, got {v!r}")
    return float(xtol), float(gtol)


class _Run:
    """Bookkeeping shared by the solvers: the history and the one way a result is made."""

    def __init__(self, P: _Problem, method: str, xtol: float, gtol: float):
        self.P, self.method, self.xtol, self.gtol = P, method, xtol, gtol
        self.hist: list = []

    def result(self, x, e, k, status: Status, why: str, J=None, cos=np.nan, rel=np.nan, gnorm=np.nan):
        conv = status is Status.CONVERGED
        if conv:  # the tests that hold, as bounds: values below a tolerance are rounding, CPU to CPU
            held = [measure_text(*m) for m in (("gradient cosine", cos, "gtol", self.gtol),
                                                ("relative step", rel, "xtol", self.xtol)) if m[1] <= m[3]]
            bound = _gradient_bound(J, e, cos, self.gtol)
            if bound is not None:
                held.append(f"||g||_inf <= {_power_of_ten_above(bound)}")
            msg = f"converged: {why}; {', '.join(held)}"
        else:
            floor = _gradient_bound(J, e, cos, ROUNDING_FLOOR)
            gtext = f"||g||_inf = {gnorm:.2g}" if floor is None else f"||g||_inf <= {_power_of_ten_above(floor)}"
            msg = (f"not converged ({status.value}): {why}; reached "
                   f"{measure_text('gradient cosine', cos, 'gtol', self.gtol)}, "
                   f"{measure_text('relative step', rel, 'xtol', self.xtol)}, {gtext}")
        return OptimResult(x, e, conv, k, msg, self.method, self.hist, self.P.n_fev, self.P.n_jev, status,
                           float(cos), float(rel), J)

    def certify(self, x, e, k, J, r, dx_full, *, fail_status: Status, fail_why: str, rank_check=True):
        """Converged if a test holds at x (and J has full rank), else the given failure."""
        cos, rel, gnorm = optimality(J, r, x, dx_full)
        if cos <= self.gtol or rel <= self.xtol:
            if rank_check and not sp.issparse(J) and self.P.n <= 2000 and _scaled_rank(J) < self.P.n:
                return self.result(x, e, k, Status.SINGULAR, f"J is rank deficient at x ({_scaled_rank(J)} < "
                                   f"{self.P.n}): J^T J is singular, x is not determined by the data there (some "
                                   "unknowns are not observable; the stationary point may be a saddle)", J, cos, rel, gnorm)
            why = ("gradient test (cosine <= gtol)" if cos <= self.gtol
                   else "step test (Gauss-Newton step <= xtol ||D x||)")
            if self.method == "newton":
                why = why.replace("Gauss-Newton", "Newton")
            return self.result(x, e, k, Status.CONVERGED, why, J, cos, rel, gnorm)
        return self.result(x, e, k, fail_status, fail_why, J, cos, rel, gnorm)


def _gn_step(solve, J, r, n):
    """The undamped Gauss-Newton step at (J, r), or None when J^T J is singular."""
    try:
        dx = solve(J, r, 0.0, np.ones(n))
    except np.linalg.LinAlgError:
        return None
    return dx if np.all(np.isfinite(dx)) else None


def _apply_last(P: _Problem, run: _Run, x, r, e, J, dx, k, mu=None):
    """The step test holds for the model step dx at x: apply that last, tiny step too (x + dx is
    closer still), unless it raises the cost (LM: unless it lowers it, as every accepted LM step
    must; GN and Newton: by more than 1e-10 relative, the rounding of a cost at its minimum). LM's
    decrease must exceed that rounding too: at a minimum the change is rounding alone, and deciding
    on its sign would make the iteration count differ from CPU to CPU."""
    x_t = x + dx
    r_t = P.r(x_t)
    e_t = _cost(r_t) if np.all(np.isfinite(r_t)) else np.inf
    if not (e_t < e * (1.0 - 1e-10) if mu is not None else e_t <= e * (1.0 + 1e-10)):
        return x, r, e, J, k
    J_t = P.J(x_t)
    run.hist.append(IterRecord(x_t.copy(), _cost(r_t), float(np.linalg.norm(dx)),
                               float(np.max(np.abs(J_t.T @ r_t), initial=0.0)), mu))
    return x_t, r_t, _cost(r_t), J_t, k + 1


def _score(run: _Run, cos: float, rel: float) -> float:
    """How far x is from passing a test: min(cos / gtol, rel / xtol), <= 1 when one holds."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = cos / run.gtol if run.gtol > 0 else (0.0 if cos == 0 else np.inf)
        b = rel / run.xtol if run.xtol > 0 else (0.0 if rel == 0 else np.inf)
    return float(np.nanmin([a, b, np.inf]))


def _polish(P: _Problem, run: _Run, solve, x, r, e, J, dx, k, mu=None, max_steps: int = 10):
    """At the rounding floor of the cost, where no decrease can be measured any more but no test
    holds yet: take Gauss-Newton steps on the strength of the gradient while they bring x closer
    to passing a test (min(cos / gtol, rel / xtol) shrinks) and the cost does not grow beyond
    rounding; stop at the first that passes."""
    cos, rel, _ = optimality(J, r, x, dx) if dx is not None else (np.inf, np.inf, 0.0)
    score = _score(run, cos, rel)
    for _ in range(max_steps):
        if dx is None or score <= 1.0 or rel > 1e-4:
            break
        x_t = x + dx
        r_t = P.r(x_t)
        if not np.all(np.isfinite(r_t)) or _cost(r_t) > e * (1.0 + 1e-8):
            break
        J_t = P.J(x_t)
        dx_t = _gn_step(solve, J_t, r_t, P.n)
        if dx_t is None:
            break
        cos_t, rel_t, gnorm_t = optimality(J_t, r_t, x_t, dx_t)
        if not _score(run, cos_t, rel_t) < score:
            break
        run.hist.append(IterRecord(x_t.copy(), _cost(r_t), float(np.linalg.norm(dx)), gnorm_t, mu))
        x, r, e, J, dx, rel, k = x_t, r_t, _cost(r_t), J_t, dx_t, rel_t, k + 1
        score = _score(run, cos_t, rel_t)
    if dx is not None and rel <= run.xtol:
        x, r, e, J, k = _apply_last(P, run, x, r, e, J, dx, k, mu)
    return x, r, e, J, dx, k


def _singular(run: _Run, x, e, k, J, r, what="J^T J"):
    cos, _, gnorm = optimality(J, r, x)
    return run.result(x, e, k, Status.SINGULAR, f"{what} is singular at x: the unknowns are not all "
                      "observable here (rank-deficient J)", J, cos, np.nan, gnorm)


def gauss_newton(residual: Residual, jacobian: Jacobian, x0, *, tol: float = 1e-10, xtol: Optional[float] = None,
                 gtol: Optional[float] = None, rtol: float = 1e-14, max_iter: int = 50,
                 linear_solver: Optional[LinearSolver] = None, check_jacobian: Optional[bool] = None) -> OptimResult:
    """Gauss-Newton: solve (J^T J) dx = -J^T r and step x <- x + dx (the lecture's form).

    Stops (module docstring) when the step test holds for the step about to be taken -- x is then
    returned as converged -- or the gradient test holds. No safeguard against a cost increase (that
    is what Levenberg-Marquardt adds): a step that makes the residual non-finite stops with
    DIVERGED; a rank-deficient J with SINGULAR ("singular", "not all observable"); a step that
    changes the cost by at most rtol relative without passing a test with STALLED.
    `linear_solver(J, r, mu=0, d)` may replace the dense solve. check_jacobian: None checks J
    against finite differences at x0 when n <= 200; True / False force it.
    """
    xtol, gtol = tolerances(tol, xtol, gtol)
    P = _Problem(residual, jacobian, x0, check_jacobian)
    run = _Run(P, "gauss_newton", xtol, gtol)
    solve = linear_solver or dense_damped_solve
    x, r = P.x0, P.r0
    e = _cost(r)
    J = P.J(x)
    dx_prev, rel_prev, flat = 0.0, np.inf, False
    for k in range(max_iter + 1):
        cos, _, gnorm = optimality(J, r, x)
        run.hist.append(IterRecord(x.copy(), e, dx_prev, gnorm))
        dx = _gn_step(solve, J, r, P.n)
        if dx is None:
            if cos <= gtol:
                return run.certify(x, e, k, J, r, None, fail_status=Status.SINGULAR, fail_why="")
            return _singular(run, x, e, k, J, r)
        cos, rel, gnorm = optimality(J, r, x, dx)
        if cos <= gtol or rel <= xtol or k == max_iter:
            if rel <= xtol:
                x, r, e, J, k = _apply_last(P, run, x, r, e, J, dx, k)
            return run.certify(x, e, k, J, r, dx, fail_status=Status.MAX_ITER,
                               fail_why=f"stopped after max_iter={max_iter} iterations")
        if flat and rel >= rel_prev:  # the cost is flat and the step no longer shrinks: rounding floor
            return run.certify(x, e, k, J, r, dx, fail_status=Status.STALLED,
                               fail_why=f"the cost changed by at most rtol={rtol:g} relative and the step "
                               "stopped shrinking")
        x_new = x + dx
        r_new = P.r(x_new)
        if not np.all(np.isfinite(r_new)):
            return run.result(x, e, k, Status.DIVERGED, f"the residual became NaN/inf after step {k + 1}",
                              J, cos, rel, gnorm)
        e_new = _cost(r_new)
        flat = abs(e - e_new) <= max(rtol, 8 * _EPS) * e
        x, r, e, rel_prev = x_new, r_new, e_new, rel
        J = P.J(x)
        dx_prev = float(np.linalg.norm(dx))
    raise AssertionError("unreachable")


def levenberg_marquardt(residual: Residual, jacobian: Jacobian, x0, *, mu0: Optional[float] = None,
                        tau: float = 1e-3, scaling: bool = False, update: str = "nielsen",
                        tol: float = 1e-10, xtol: Optional[float] = None, gtol: Optional[float] = None,
                        rtol: float = 1e-14, max_iter: int = 500, linear_solver: Optional[LinearSolver] = None,
                        check_jacobian: Optional[bool] = None) -> OptimResult:
    """Levenberg-Marquardt: solve (J^T J + mu D) dx = -J^T r; accept the step if e decreases.

    mu0: initial damping; None gives mu0 = tau * max(diag(J^T J)) (Madsen, Nielsen & Tingleff).
    scaling: False gives D = I (the lecture's form); True gives Marquardt's D = diag(J^T J), kept as the
      running maximum over iterations (as MINPACK does) so the scaling never collapses.
    update: "nielsen" adapts mu from the gain ratio rho = actual / predicted decrease
      (accept if the cost decreases: mu *= max(1/3, 1 - (2 rho - 1)^3), nu = 2; reject: mu *= nu,
      nu *= 2); "simple" is the classic rule: mu /= 10 on success, mu *= 10 on failure.
    Large mu -> a short gradient-descent step dx ~ -g / mu; small mu -> the Gauss-Newton step.
    Stopping rules: module docstring. After an accepted step the gradient test is checked; when
    the step was small, the undamped Gauss-Newton step at the new x is computed for the step test
    (a damped step is never the test). A rejected trial whose Gauss-Newton model promises no
    relative decrease above max(rtol, 8 eps) ends the run (STALLED unless a test holds).
    `linear_solver(J, r, mu, d)` may replace the dense solve (the factor graph plugs a banded one in).

    Long because accepting, rejecting and stalling share the loop's state (x, J, g, mu, nu) and
    read best as one loop, as in the lecture's pseudocode.
    """
    if update not in ("nielsen", "simple"):
        raise ValueError(f"update must be 'nielsen' or 'simple', got {update!r}")
    xtol, gtol = tolerances(tol, xtol, gtol)
    P = _Problem(residual, jacobian, x0, check_jacobian)
    run = _Run(P, "levenberg_marquardt", xtol, gtol)
    solve = linear_solver or dense_damped_solve
    x, r = P.x0, P.r0
    e = _cost(r)
    J = P.J(x)
    diag = diag_JtJ(J)
    d = np.maximum(diag, np.finfo(float).tiny) if scaling else np.ones(P.n)
    if mu0 is None:
        mu = tau * float(max(diag.max(initial=0.0), 1e-300)) if not scaling else tau
    else:
        mu = float(mu0)
        if not np.isfinite(mu) or mu < 0:
            raise ValueError(f"mu0 must be a non-negative number, got {mu0!r}")
    nu = 2.0
    cos, _, gnorm = optimality(J, r, x)
    g = J.T @ r
    run.hist.append(IterRecord(x.copy(), e, 0.0, gnorm, mu))
    if cos <= gtol:
        return run.certify(x, e, 0, J, r, None, fail_status=Status.MAX_ITER, fail_why="")
    k = trials = 0
    stall_floor = max(rtol, 8 * _EPS)
    while k < max_iter:
        trials += 1
        if trials > 10 * max_iter + 50:
            return run.certify(x, e, k, J, r, _gn_step(solve, J, r, P.n), fail_status=Status.STALLED,
                               fail_why=f"{trials - 1} trials without enough accepted steps")
        try:
            dx = solve(J, r, mu, d)
            ok_solve = bool(np.all(np.isfinite(dx)))
        except np.linalg.LinAlgError:
            ok_solve = False
        if not ok_solve:
            mu, nu = mu * nu, nu * 2.0
            if mu > 1e300:
                return _singular(run, x, e, k, J, r, "J^T J + mu D")
            continue
        x_new = x + dx
        r_new = P.r(x_new)
        e_new = _cost(r_new) if np.all(np.isfinite(r_new)) else np.inf
        predicted = 0.5 * float(dx @ (mu * d * dx - g))  # L(0) - L(dx) of the linear model, >= 0
        rho = (e - e_new) / predicted if predicted > 0 else (1.0 if e_new < e else -1.0)
        if e_new < e:  # accepted
            k += 1
            if update == "nielsen":
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
            else:
                mu /= 10.0
            x, r, e = x_new, r_new, e_new
            J = P.J(x)
            g = J.T @ r
            if scaling:
                d = np.maximum(d, diag_JtJ(J))
            cos, rel, gnorm = optimality(J, r, x, dx)
            run.hist.append(IterRecord(x.copy(), e, float(np.linalg.norm(dx)), gnorm, mu))
            if cos <= gtol:
                return run.certify(x, e, k, J, r, None, fail_status=Status.MAX_ITER, fail_why="")
            if rel <= max(xtol, 1e-3):  # close: does the undamped step confirm it?
                dx_gn = _gn_step(solve, J, r, P.n)
                if dx_gn is not None and optimality(J, r, x, dx_gn)[1] <= xtol:
                    x, r, e, J, k = _apply_last(P, run, x, r, e, J, dx_gn, k, mu)
                    return run.certify(x, e, k, J, r, dx_gn, fail_status=Status.MAX_ITER, fail_why="")
            continue
        # rejected: more damping, shorter and more gradient-like step
        run.hist.append(IterRecord(x_new.copy(), float(e_new), float(np.linalg.norm(dx)), gnorm, mu, accepted=False))
        if update == "nielsen":
            mu, nu = mu * nu, nu * 2.0
        else:
            mu *= 10.0
        if predicted <= stall_floor * e or mu > 1e300:
            dx_gn = _gn_step(solve, J, r, P.n)
            if dx_gn is None:
                return _singular(run, x, e, k, J, r)
            pred_gn = 0.5 * float(np.sum(np.square(dense(J @ dx_gn))))
            if pred_gn <= stall_floor * e or mu > 1e300 or np.all(np.abs(dx) <= _EPS * np.abs(x)):
                x, r, e, J, dx_gn, k = _polish(P, run, solve, x, r, e, J, dx_gn, k, mu)
                return run.certify(x, e, k, J, r, dx_gn, fail_status=Status.STALLED,
                                   fail_why="no step decreases the cost (the linear model promises "
                                   f"{_promise_text(pred_gn / e if e > 0 else 0.0)} relative)")
    return run.certify(x, e, k, J, r, _gn_step(solve, J, r, P.n), fail_status=Status.MAX_ITER,
                       fail_why=f"stopped after max_iter={max_iter} iterations")


def gradient_descent(residual: Residual, jacobian: Jacobian, x0, *, step: float = 1e-2,
                     line_search: bool = False, shrink: float = 0.5, armijo: float = 1e-4,
                     tol: float = 1e-10, xtol: Optional[float] = None, gtol: Optional[float] = None,
                     rtol: float = 1e-14, max_iter: int = 1000, check_jacobian: Optional[bool] = None) -> OptimResult:
    """Gradient descent x_{k+1} = x_k - alpha g(x_k), g = J^T r.

    line_search=False: fixed alpha = step (too large diverges or zig-zags; too small crawls).
    line_search=True: backtracking from alpha = step, shrinking by `shrink` until the Armijo
    condition e(x - alpha g) <= e(x) - armijo alpha ||g||^2 holds.
    Stopping rules: module docstring; the step test uses the Gauss-Newton step at x (computed for
    the test only), never the gradient step, whose length is alpha ||g|| whatever the distance.
    """
    if not step > 0:
        raise ValueError(f"step (alpha) must be positive, got {step!r}")
    xtol, gtol = tolerances(tol, xtol, gtol)
    P = _Problem(residual, jacobian, x0, check_jacobian)
    run = _Run(P, "gradient_descent", xtol, gtol)
    x, r = P.x0, P.r0
    e = _cost(r)
    J = P.J(x)
    dx_prev, rel_prev, flat = 0.0, np.inf, False
    for k in range(max_iter + 1):
        g = np.asarray(J.T @ r).ravel()
        dx_gn = _gn_step(dense_damped_solve, J, r, P.n)
        cos, rel, gnorm = optimality(J, r, x, dx_gn)
        if dx_gn is None:
            rel = np.nan
        run.hist.append(IterRecord(x.copy(), e, dx_prev, gnorm))
        if cos <= gtol or rel <= xtol or k == max_iter:
            return run.certify(x, e, k, J, r, dx_gn, fail_status=Status.MAX_ITER,
                               fail_why=f"stopped after max_iter={max_iter} iterations")
        if flat and not rel < rel_prev:
            return run.certify(x, e, k, J, r, dx_gn, fail_status=Status.STALLED,
                               fail_why=f"the cost changed by at most rtol={rtol:g} relative and the "
                               f"Gauss-Newton step stopped shrinking (alpha={alpha:g})")
        alpha = step
        while True:
            dx = -alpha * g
            r_new = P.r(x + dx)
            e_new = _cost(r_new) if np.all(np.isfinite(r_new)) else np.inf
            # Armijo, with the cost's rounding allowed for: at the floor of e the gradient still points the way
            if not line_search or e_new <= e - armijo * alpha * float(g @ g) + 4 * _EPS * e or alpha < 1e-20:
                break
            alpha *= shrink
        if not np.isfinite(e_new) or e_new > 1e300:
            return run.result(x, e, k, Status.DIVERGED, f"the cost became inf/NaN at iteration {k + 1} (step "
                              f"alpha={alpha:g} too large)", J, cos, rel, gnorm)
        flat = abs(e - e_new) <= max(rtol, 8 * _EPS) * e
        x, r, e, rel_prev = x + dx, r_new, e_new, rel
        J = P.J(x)
        dx_prev = float(np.linalg.norm(dx))
    raise AssertionError("unreachable")


def newton(residual: Residual, jacobian: Jacobian, x0, *, hessian: Optional[Callable] = None,
           tol: float = 1e-10, xtol: Optional[float] = None, gtol: Optional[float] = None, rtol: float = 1e-14,
           max_iter: int = 50, check_jacobian: Optional[bool] = None) -> OptimResult:
    """Newton's method on e(x): solve (nabla^2 e) dx = -g, x <- x + dx.

    hessian(x) -> (n, n) the exact Hessian of e, i.e. J^T J + sum_i r_i nabla^2 r_i; None uses
    central finite differences of g (numerical_hessian). Pure Newton: where the Hessian is not
    positive definite the step may go uphill (the notebook shows it); a singular Hessian stops
    with SINGULAR, and a stop at a stationary point whose Hessian is not positive definite (a
    saddle or a maximum: pure Newton is attracted by any stationary point) is converged=False.
    Stopping rules: module docstring, the step test on the Newton step about to be taken.
    """
    xtol, gtol = tolerances(tol, xtol, gtol)
    P = _Problem(residual, jacobian, x0, check_jacobian)
    run = _Run(P, "newton", xtol, gtol)
    x, r = P.x0, P.r0
    e = _cost(r)
    J = P.J(x)

    def hess(x):
        H = np.asarray(hessian(x), dtype=float) if hessian is not None else numerical_hessian(P.residual_fn, P.jacobian_fn, x)
        if H.shape != (P.n, P.n):
            raise ValueError(f"hessian(x) returned shape {H.shape}, expected ({P.n}, {P.n})")
        return H

    def done(k, Hs, dx, fail_status, fail_why):
        cos, rel, gnorm = optimality(J, r, x, dx)
        lam_min = float(np.linalg.eigvalsh(Hs).min())
        if (cos <= gtol or rel <= xtol) and lam_min <= 0:
            return run.result(x, e, k, Status.STALLED, "a stationary point that is not a minimum: the Hessian "
                              f"has an eigenvalue {lam_min:.3g} <= 0 (a saddle or a maximum)", J, cos, rel, gnorm)
        return run.certify(x, e, k, J, r, dx, fail_status=fail_status, fail_why=fail_why)

    dx_prev, rel_prev, flat = 0.0, np.inf, False
    for k in range(max_iter + 1):
        cos, _, gnorm = optimality(J, r, x)
        run.hist.append(IterRecord(x.copy(), e, dx_prev, gnorm))
        g = np.asarray(J.T @ r).ravel()
        Hs = hess(x)
        try:
            dx = np.linalg.solve(Hs, -g)
        except np.linalg.LinAlgError:
            return run.result(x, e, k, Status.SINGULAR, f"the Hessian is singular at iteration {k + 1}", J, cos,
                              np.nan, gnorm)
        cos, rel, gnorm = optimality(J, r, x, dx)
        if cos <= gtol or rel <= xtol or k == max_iter:
            if rel <= xtol and float(np.linalg.eigvalsh(Hs).min()) > 0:
                x, r, e, J, k = _apply_last(P, run, x, r, e, J, dx, k)
            return done(k, Hs, dx, Status.MAX_ITER, f"stopped after max_iter={max_iter} iterations")
        if flat and rel >= rel_prev:
            return done(k, Hs, dx, Status.STALLED, f"the cost changed by at most rtol={rtol:g} relative and "
                        "the step stopped shrinking")
        r_new = P.r(x + dx)
        if not np.all(np.isfinite(r_new)):
            return run.result(x, e, k, Status.DIVERGED, f"the residual became NaN/inf after step {k + 1}", J, cos,
                              rel, gnorm)
        e_new = _cost(r_new)
        flat = abs(e - e_new) <= max(rtol, 8 * _EPS) * e
        x, r, e, rel_prev = x + dx, r_new, e_new, rel
        J = P.J(x)
        dx_prev = float(np.linalg.norm(dx))
    raise AssertionError("unreachable")


@dataclass
class ExampleProblem:
    """The 2-D problem of notebooks 03-06: locate a position x = (x_1, x_2) [m] from ranges to beacons.

    r_i(x) = ||x - b_i|| - rho_i,  J_i = (x - b_i)^T / ||x - b_i||,
    nabla^2 e = J^T J + sum_i r_i (I - u_i u_i^T) / ||x - b_i||   (u_i = J_i^T, e = 1/2 ||r||^2).
    beacons_m (k, 2), ranges_m (k,) measured ranges rho_i, x_true_m (2,), x0_m (2,) the common start;
    xlim / ylim frame the contour plots.
    """

    beacons_m: np.ndarray
    ranges_m: np.ndarray
    x_true_m: np.ndarray
    x0_m: np.ndarray
    sigma_m: float
    xlim: tuple = (-30.0, 70.0)
    ylim: tuple = (-60.0, 95.0)

    def residual(self, x) -> np.ndarray:
        return np.linalg.norm(np.asarray(x, dtype=float) - self.beacons_m, axis=1) - self.ranges_m

    def jacobian(self, x) -> np.ndarray:
        d = np.asarray(x, dtype=float) - self.beacons_m
        return d / np.linalg.norm(d, axis=1)[:, None]

    def hessian(self, x) -> np.ndarray:
        d = np.asarray(x, dtype=float) - self.beacons_m
        dist = np.linalg.norm(d, axis=1)
        u = d / dist[:, None]
        r = dist - self.ranges_m
        curvature = (np.eye(2)[None] - u[:, :, None] * u[:, None, :]) / dist[:, None, None]
        return u.T @ u + np.einsum("i,ijk->jk", r, curvature)

    def cost(self, x) -> float:
        r = self.residual(x)
        return 0.5 * float(r @ r)


def example_problem(*, beacons_m=((0.0, 0.0), (40.0, 0.0), (15.0, 6.0)), x_true_m=(25.0, 45.0),
                    x0_m=(-20.0, 80.0), sigma_m: float = 0.5, seed: int = 2021) -> ExampleProblem:
    """The shared example of notebooks 03-06: ranges [m] with N(0, sigma_m^2) noise (seeded) from
    x_true_m to beacons nearly on a line, so the valley of e(x) is long and curved and a mirror
    local minimum lies on the other side of the beacons."""
    beacons = as_array("beacons_m", beacons_m, shape=(None, 2))
    x_true = as_vector("x_true_m", x_true_m, 2)
    rng = np.random.default_rng(seed)
    ranges = np.linalg.norm(x_true - beacons, axis=1) + sigma_m * rng.standard_normal(len(beacons))
    return ExampleProblem(beacons, ranges, x_true, as_vector("x0_m", x0_m, 2).copy(), float(sigma_m))
