"""Robust loss functions rho(u), their derivatives and IRLS weights (floor 1).

Derived in notebooks/07_robust_estimation.ipynb. For a normalised residual u = r / sigma the robust
cost is sum_i rho(u_i); setting its gradient to zero gives the weighted normal equations with the
IRLS weight w(u) = psi(u) / u, psi = rho'. Each loss has a width k (in units of sigma).

    name           rho(u)                                   w(u) = psi(u)/u
    L2             u^2 / 2                                  1
    L1             |u|                                      1 / |u|        (capped near u = 0)
    Huber(k)       u^2/2 (|u| <= k);  k|u| - k^2/2          1 ; k / |u|
    Cauchy(k)      k^2/2 log(1 + (u/k)^2)                   1 / (1 + (u/k)^2)
    GemanMcClure(k) (u^2/2) / (1 + (u/k)^2)                 1 / (1 + (u/k)^2)^2
    CauchyLike(k)  u^2/2 (|u| <= k);  k^2 (1/2 + log(|u|/k)) 1 ; k^2 / u^2

(Geman-McClure is written as in GTSAM's noiseModel::mEstimator, so that all losses behave like
u^2/2 near zero.) rho(u) sums to the cost that robust FGO and IRLS minimise. dpsi(u) = rho''(u) is
the exact curvature the factor graph's Newton steps use once the weights settle.

One registry: `get(name, k)` (and `kernel(name, k)`, None for plain least squares) is how the EKF,
IRLS, the factor graph and RTK turn a loss name into a Loss, so a name means the same everywhere.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import lsq
from ._validate import as_array, as_vector, positive

L1_EPS = 1e-6
"""L1's weight 1/|u| is capped at 1/L1_EPS so IRLS stays finite at u = 0."""


@dataclass(frozen=True, repr=False)
class Loss:
    """Base class: rho(u), psi(u) = rho'(u), weight(u) = psi(u)/u, vectorized over numpy arrays.
    The width k (in sigmas of the whitened residual) must be a positive number."""

    k: float = 1.0
    name = "loss"

    def __post_init__(self):
        try:
            k = float(self.k)
        except (TypeError, ValueError):
            raise TypeError(f"{type(self).__name__}: the width k must be a number (in sigmas), got {self.k!r}") from None
        if not np.isfinite(k) or k <= 0:
            raise ValueError(f"{type(self).__name__}: the width k must be a positive number of sigmas "
                             f"(e.g. Huber(1.345), Cauchy(2.3849)), got k={self.k!r}")

    def rho(self, u):
        raise NotImplementedError

    def psi(self, u):
        raise NotImplementedError

    def weight(self, u):
        raise NotImplementedError

    def dpsi(self, u):
        """rho''(u) = psi'(u), the curvature of the loss (negative where it redescends)."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(k={self.k:g})"


@dataclass(frozen=True, repr=False)
class L2(Loss):
    name = "L2"

    def rho(self, u):
        u = np.asarray(u, dtype=float)
        return 0.5 * u * u

    def psi(self, u):
        return np.asarray(u, dtype=float).copy()

    def weight(self, u):
        return np.ones_like(np.asarray(u, dtype=float))

    def dpsi(self, u):
        return np.ones_like(np.asarray(u, dtype=float))

    def __repr__(self) -> str:
        return "L2()"


@dataclass(frozen=True, repr=False)
class L1(Loss):
    name = "L1"

    def rho(self, u):
        return np.abs(np.asarray(u, dtype=float))

    def psi(self, u):
        return np.sign(np.asarray(u, dtype=float))

    def weight(self, u):
        return 1.0 / np.maximum(np.abs(np.asarray(u, dtype=float)), L1_EPS)

    def dpsi(self, u):
        return np.zeros_like(np.asarray(u, dtype=float))

    def __repr__(self) -> str:
        return "L1()"


@dataclass(frozen=True, repr=False)
class Huber(Loss):
    k: float = 1.345
    name = "Huber"

    def rho(self, u):
        a = np.abs(np.asarray(u, dtype=float))
        return np.where(a <= self.k, 0.5 * a * a, self.k * a - 0.5 * self.k**2)

    def psi(self, u):
        u = np.asarray(u, dtype=float)
        return np.clip(u, -self.k, self.k)

    def weight(self, u):
        a = np.abs(np.asarray(u, dtype=float))
        return np.where(a <= self.k, 1.0, self.k / np.maximum(a, 1e-300))

    def dpsi(self, u):
        return np.where(np.abs(np.asarray(u, dtype=float)) <= self.k, 1.0, 0.0)


@dataclass(frozen=True, repr=False)
class Cauchy(Loss):
    k: float = 2.3849
    name = "Cauchy"

    def rho(self, u):
        u = np.asarray(u, dtype=float)
        return 0.5 * self.k**2 * np.log1p((u / self.k) ** 2)

    def psi(self, u):
        u = np.asarray(u, dtype=float)
        return u / (1.0 + (u / self.k) ** 2)

    def weight(self, u):
        u = np.asarray(u, dtype=float)
        return 1.0 / (1.0 + (u / self.k) ** 2)

    def dpsi(self, u):
        s = (np.asarray(u, dtype=float) / self.k) ** 2
        return (1.0 - s) / (1.0 + s) ** 2


@dataclass(frozen=True, repr=False)
class GemanMcClure(Loss):
    k: float = 1.0
    name = "GemanMcClure"

    def rho(self, u):
        u = np.asarray(u, dtype=float)
        return 0.5 * u * u / (1.0 + (u / self.k) ** 2)

    def psi(self, u):
        u = np.asarray(u, dtype=float)
        return u / (1.0 + (u / self.k) ** 2) ** 2

    def weight(self, u):
        u = np.asarray(u, dtype=float)
        return 1.0 / (1.0 + (u / self.k) ** 2) ** 2

    def dpsi(self, u):
        s = (np.asarray(u, dtype=float) / self.k) ** 2
        return (1.0 - 3.0 * s) / (1.0 + s) ** 3


@dataclass(frozen=True, repr=False)
class CauchyLike(Loss):
    """The EKF's NIS inflation as a loss: weight w(u) = min(1, k^2 / u^2), i.e. the measurement's
    noise is scaled by max(1, u^2 / k^2) (R_i <- R_i u^2 / g with g = k^2 a chi-square gate).

        rho(u) = u^2 / 2 (|u| <= k),   k^2 (1/2 + log(|u| / k)) beyond;   psi(u) = k^2 / u beyond.

    Redescending like Cauchy (psi falls as 1/u; Cauchy's psi = u / (1 + (u/k)^2) does too), not
    monotone like Huber. k = sqrt(chi2_gate(0.95)) = 1.96 is the course EKF's historic default."""

    k: float = 1.959964
    name = "CauchyLike"

    def rho(self, u):
        a = np.abs(np.asarray(u, dtype=float))
        k2 = self.k ** 2
        return np.where(a <= self.k, 0.5 * a * a, k2 * (0.5 + np.log(np.maximum(a, self.k) / self.k)))

    def psi(self, u):
        u = np.asarray(u, dtype=float)
        return np.where(np.abs(u) <= self.k, u, self.k ** 2 / np.where(np.abs(u) <= self.k, 1.0, u))

    def weight(self, u):
        a = np.abs(np.asarray(u, dtype=float))
        return np.where(a <= self.k, 1.0, (self.k / np.maximum(a, self.k)) ** 2)

    def dpsi(self, u):
        a = np.abs(np.asarray(u, dtype=float))
        return np.where(a <= self.k, 1.0, -(self.k / np.maximum(a, self.k)) ** 2)


_LOSSES = {"l2": L2, "l1": L1, "huber": Huber, "cauchy": Cauchy, "gemanmcclure": GemanMcClure,
           "cauchylike": CauchyLike}
"""The one registry of loss names (keys without case, '-' or '_': 'cauchy_like' is 'CauchyLike')."""


def get(name, k: float | None = None) -> Loss:
    """A loss by name ('L2', 'L1', 'Huber', 'Cauchy', 'GemanMcClure', 'CauchyLike'; case, '-' and
    '_' ignored, so 'geman-mcclure' and 'cauchy_like' work) with width k (None: its default), or a
    Loss as it is."""
    if isinstance(name, Loss):
        return name
    key = name.lower().replace("-", "").replace("_", "") if isinstance(name, str) else None
    if key not in _LOSSES:
        raise ValueError(f"unknown loss {name!r}; choose one of L2, L1, Huber, Cauchy, GemanMcClure, CauchyLike")
    cls = _LOSSES[key]
    if k is None or cls in (L2, L1):
        return cls()
    return cls(k=positive("k (kernel width)", k))


def kernel(loss, k: float | None = None) -> Loss | None:
    """The robust kernel of an estimator: get(loss, k), or None for plain least squares (loss None,
    'L2' or an L2 instance). What the EKF and the factor graph read their `loss` through."""
    if loss is None:
        return None
    out = get(loss, k)
    return None if isinstance(out, L2) else out


@dataclass
class IrlsResult:
    """x: estimate; cost: the robust cost sum_i rho(u_i) at x; weights: final IRLS weights (m,);
    iterations: weighted solves; converged (the step test holds at x), status (optim.Status) and
    message; history: list of iterates (path: the same as an (iterations + 1, n) array); cov: the
    covariance of the last weighted solve, (H^T W Sigma^{-1} H)^{-1} (Sigma_x: the same)."""

    x: np.ndarray
    weights: np.ndarray
    iterations: int
    converged: bool
    message: str
    history: list
    cov: np.ndarray
    cost: float = float("nan")
    status: object = None

    @property
    def Sigma_x(self) -> np.ndarray:
        return self.cov

    @property
    def path(self) -> np.ndarray:
        return np.array(self.history)


def irls(H, z, loss: Loss | str = "huber", Sigma=None, *, x0=None, tol: float = 1e-10,
         max_iter: int = 100) -> IrlsResult:
    """Iteratively reweighted least squares for z = H x + v with a robust loss.

    Each iteration: u = W (H x - z) (whitened residuals r = h(x) - z, W^T W = Sigma^{-1}), w = loss.weight(u),
    then solve the weighted LS problem with weights w on the whitened rows (course_lib.lsq.solve).
    Starts from the L2 solution unless x0 is given. The stopping rule is course_lib.optim's step
    test (the IRLS step is the Gauss-Newton step of the reweighted problem): converged when
    ||D dx|| <= tol ||D x||, D = diag of the column norms of the weighted whitened H; the message
    also gives the gradient cosine max_j |A_j^T b| / (||A_j|| ||b||) of the weighted problem.
    max_iter reached, or weights that leave the unknowns unobservable, give converged=False.
    """
    from .optim import Status

    loss = get(loss)
    H = as_array("H", H, ndim=2)
    m, n = H.shape
    z = as_vector("z", z, m)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a non-negative number, got {tol!r}")
    W = np.eye(m) if Sigma is None else lsq.whiten(Sigma, m)
    Hw, zw = W @ H, W @ z
    x = lsq.solve(Hw, zw).x if x0 is None else as_vector("x0", x0, n).copy()
    hist = [x.copy()]
    cov = np.full((n, n), np.nan)

    def done(it, status, why, cos, rel):
        u = Hw @ x - zw
        cost = float(np.sum(loss.rho(u)))
        msg = (f"{'converged' if status is Status.CONVERGED else f'not converged ({status.value})'}: {why}; "
               f"relative step {rel:.2g} (tol={tol:g}), gradient cosine {cos:.2g}")
        return IrlsResult(x, loss.weight(u), it, status is Status.CONVERGED, msg, hist, cov, cost, status)

    cos = rel = float("nan")
    for it in range(1, max_iter + 1):
        u = Hw @ x - zw
        sw = np.sqrt(loss.weight(u))
        A, b = Hw * sw[:, None], (zw - Hw @ x) * sw
        D = np.linalg.norm(A, axis=0)
        cos = float(np.max(np.abs(A.T @ b) / np.maximum(D * np.linalg.norm(b), 1e-300)))
        try:
            res = lsq.solve(A, zw * sw)
        except lsq.RankDeficientError as exc:
            return done(it - 1, Status.SINGULAR, f"the weighted problem is singular ({exc}): the weights leave "
                        "unknowns unobservable", cos, rel)
        dx = res.x - x
        x, cov = res.x, res.Sigma_x
        hist.append(x.copy())
        num, den = float(np.linalg.norm(D * dx)), float(np.linalg.norm(D * x))
        rel = 0.0 if num == 0 else (num / den if den > 0 else np.inf)
        if rel <= tol:
            return done(it, Status.CONVERGED, "step test (IRLS step below tol of ||D x||)", cos, rel)
    return done(max_iter, Status.MAX_ITER, f"stopped after max_iter={max_iter} iterations", cos, rel)
