"""Integer least squares by LAMBDA: decorrelation (Z-transform) and the MLAMBDA search.

Given the float ambiguities a_hat (n,) and their covariance Q_a (n, n), integer least squares is

    a_check = argmin_{a in Z^n} (a - a_hat)^T Q_a^{-1} (a - a_hat).

LAMBDA (Teunissen 1995) solves it in two steps, both written here from the papers:

1. **Decorrelation.** Factor Q_a = L^T D L (L unit lower triangular, D diagonal: the "LtDL"
   factorization of de Jonge & Tiberius 1996) and reduce it by integer Gauss transformations
   (column j of L minus round(L_ij) times column i) and permutations of neighbouring ambiguities
   (swap j and j+1 when it makes d_j + L_{j+1,j}^2 d_{j+1} < d_{j+1}, so that the conditional
   variances come out sorted). Every step is an integer unimodular matrix; their product Z gives
   z_hat = Z^T a_hat with Q_z = Z^T Q_a Z = L^T D L (the reduced factors), nearly diagonal.
2. **Search.** Depth-first enumeration of the integer points inside the ellipsoid
   (z - z_hat)^T Q_z^{-1} (z - z_hat) <= chi^2, component by component from the last one, each
   component at its conditional estimate z_bar_k = z_hat_k + sum_{j>k} L_jk (z_j - z_bar_j) and then
   zig-zagging outwards (Schnorr-Euchner order); once m candidates are held, chi^2 shrinks to the
   largest of their squared norms (MLAMBDA, Chang, Yang & Zhou 2005).

The integers found are mapped back by a = Z^{-T} z. Derived in notebooks/16_rtk_carrier_phase.ipynb.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LambdaCandidates", "ltdl", "decorrelate", "lambda_search", "ratio_test", "bootstrap_failure_rate"]

_LOOP_MAX = 1_000_000


def _round(x: float) -> float:
    """Nearest integer, halves upwards: floor(x + 1/2) (as RTKLIB's ROUND; numpy rounds halves to even)."""
    return float(math.floor(x + 0.5))


def ltdl(Q_a):
    """Factor a symmetric positive-definite Q = L^T diag(d) L, L unit lower triangular.

    Returns L (n, n) and d (n,). Raises ValueError naming Q_a if it is not positive definite.
    Computed from the last row up (de Jonge & Tiberius 1996, section 3.3)."""
    A = np.array(Q_a, dtype=float)
    n = A.shape[0]
    L = np.zeros((n, n))
    d = np.zeros(n)
    for i in range(n - 1, -1, -1):
        d[i] = A[i, i]
        if not (d[i] > 0.0) or not np.isfinite(d[i]):
            raise ValueError(f"Q_a must be positive definite (the LtDL factorization met a conditional "
                             f"variance {d[i]:.3g} <= 0 at ambiguity {i})")
        L[i, :i + 1] = A[i, :i + 1] / np.sqrt(d[i])
        for j in range(i):
            A[j, :j + 1] -= L[i, :j + 1] * L[i, j]
        L[i, :i + 1] /= L[i, i]
    return L, d


def _gauss(L, Z, i: int, j: int) -> None:
    """Integer Gauss transformation: column j of L and Z minus round(L_ij) times column i."""
    mu = _round(L[i, j])
    if mu != 0.0:
        L[i:, j] -= mu * L[i:, i]
        Z[:, j] -= mu * Z[:, i]


def _permute(L, d, j: int, delta: float, Z) -> None:
    """Swap ambiguities j and j+1 and update L, d, Z (de Jonge & Tiberius 1996, eq. 3.15-3.18)."""
    eta = d[j] / delta
    lam = d[j + 1] * L[j + 1, j] / delta
    d[j] = eta * d[j + 1]
    d[j + 1] = delta
    a0 = L[j, :j].copy()
    a1 = L[j + 1, :j].copy()
    L[j, :j] = -L[j + 1, j] * a0 + a1
    L[j + 1, :j] = eta * a0 + lam * a1
    L[j + 1, j] = lam
    tmp = L[j + 2:, j].copy()
    L[j + 2:, j] = L[j + 2:, j + 1]
    L[j + 2:, j + 1] = tmp
    tmp = Z[:, j].copy()
    Z[:, j] = Z[:, j + 1]
    Z[:, j + 1] = tmp


def decorrelate(Q_a):
    """LAMBDA reduction: Z (n, n) integer unimodular, L, d with Z^T Q_a Z = L^T diag(d) L.

    Gauss transformations make |L_ij| <= 1/2; a permutation swaps j, j+1 whenever the new
    conditional variance d_j + L_{j+1,j}^2 d_{j+1} is smaller than d_{j+1}; then the sweep restarts
    from the end. Stops when no swap applies (at most finitely many: each swap reduces d_{j+1})."""
    L, d = ltdl(Q_a)
    n = d.size
    Z = np.eye(n)
    j = k = n - 2
    while j >= 0:
        if j <= k:
            for i in range(j + 1, n):
                _gauss(L, Z, i, j)
        delta = d[j] + L[j + 1, j] ** 2 * d[j + 1]
        if delta + 1e-6 < d[j + 1]:
            _permute(L, d, j, delta, Z)
            k = j
            j = n - 2
        else:
            j -= 1
    return Z, L, d


def _search(L, d, z_hat, m: int):
    """MLAMBDA shrinking-ellipsoid search: the m integer vectors nearest to z_hat in the metric of
    Q_z^{-1} = (L^T D L)^{-1}, and their squared norms, best first."""
    n = d.size
    S = np.zeros((n, n))  # S[k, i] = sum_{j>k} (z_j - z_bar_j) L_ji
    dist = np.zeros(n)
    z_bar = np.zeros(n)
    z = np.zeros(n)
    step = np.zeros(n)
    cand = np.zeros((m, n))
    norms = np.full(m, np.inf)
    n_found, i_max, chi2 = 0, 0, np.inf
    k = n - 1
    z_bar[k] = z_hat[k]
    z[k] = _round(z_bar[k])
    y = z_bar[k] - z[k]
    step[k] = 1.0 if y > 0 else -1.0
    for _ in range(_LOOP_MAX):
        new = dist[k] + y * y / d[k]
        if new < chi2:
            if k != 0:  # go down one level: the next component's conditional estimate
                k -= 1
                dist[k] = new
                S[k, :k + 1] = S[k + 1, :k + 1] + (z[k + 1] - z_bar[k + 1]) * L[k + 1, :k + 1]
                z_bar[k] = z_hat[k] + S[k, k]
                z[k] = _round(z_bar[k])
                y = z_bar[k] - z[k]
                step[k] = 1.0 if y > 0 else -1.0
            else:  # a full integer vector inside the ellipsoid
                if n_found < m:
                    if n_found == 0 or new > norms[i_max]:
                        i_max = n_found
                    cand[n_found], norms[n_found] = z, new
                    n_found += 1
                else:
                    if new < norms[i_max]:
                        cand[i_max], norms[i_max] = z, new
                        i_max = int(np.argmax(norms))
                    chi2 = norms[i_max]
                z[0] += step[0]  # next integer of the lowest component, zig-zag
                y = z_bar[0] - z[0]
                step[0] = -step[0] - (1.0 if step[0] > 0 else -1.0)
        else:
            if k == n - 1:
                break
            k += 1  # go up one level and try its next integer
            z[k] += step[k]
            y = z_bar[k] - z[k]
            step[k] = -step[k] - (1.0 if step[k] > 0 else -1.0)
    else:  # pragma: no cover - only for pathological input
        raise RuntimeError("LAMBDA search did not finish within its loop limit")
    order = np.argsort(norms, kind="stable")
    return cand[order], norms[order]


@dataclass
class LambdaCandidates:
    """Integer least-squares result: candidates (m, n) best first (integers, in the original
    ambiguities), sq_norms (m,) their squared norms (a - a_hat)^T Q_a^{-1} (a - a_hat), and
    ratio = sq_norms[1] / sq_norms[0] (inf for m = 1 or a zero best norm). Z, L, d: the
    decorrelation (Z^T Q_a Z = L^T diag(d) L); z_hat = Z^T a_hat."""

    candidates: np.ndarray
    sq_norms: np.ndarray
    ratio: float
    Z: np.ndarray
    L: np.ndarray
    d: np.ndarray
    z_hat: np.ndarray

    @property
    def best(self) -> np.ndarray:
        return self.candidates[0]


def lambda_search(a_float, Q_a, *, candidates: int = 2) -> LambdaCandidates:
    """Integer least squares by LAMBDA (decorrelation + MLAMBDA search), see the module docstring.

    a_float (n,) float ambiguities [cycles]; Q_a (n, n) their covariance [cycles^2], symmetric
    positive definite; candidates: how many integer vectors to return (>= 1; 2 gives the ratio).
    Same results as RTKLIB's ``lambda`` (tested against pyrtklib)."""
    a = np.asarray(a_float, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"a_float must be a non-empty vector of float ambiguities, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("a_float contains NaN or inf")
    Q = np.asarray(Q_a, dtype=float)
    n = a.size
    if Q.shape != (n, n):
        raise ValueError(f"Q_a must have shape ({n}, {n}) to match a_float, got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q_a contains NaN or inf")
    if not np.allclose(Q, Q.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(Q).max()))):
        raise ValueError("Q_a must be symmetric")
    m = int(candidates)
    if m < 1:
        raise ValueError(f"candidates must be >= 1, got {candidates!r}")
    Z, L, d = decorrelate(Q)
    z_hat = Z.T @ a
    # search around the fractional part (integers are shifted back afterwards: better conditioned)
    shift = np.floor(z_hat + 0.5)
    zc, norms = _search(L, d, z_hat - shift, m)
    zc = zc + shift
    cand = np.linalg.solve(Z.T, zc.T).T  # a = Z^{-T} z
    cand = np.round(cand)
    ratio = float(norms[1] / norms[0]) if m >= 2 and norms[0] > 0 else np.inf
    return LambdaCandidates(cand, norms, ratio, Z, L, d, z_hat)


def ratio_test(sq_norms, threshold: float = 3.0) -> bool:
    """Accept the best integer vector when the second-best is `threshold` times farther:
    ||a_2 - a_hat||^2_Q / ||a_1 - a_hat||^2_Q >= threshold (RTKLIB's default 3)."""
    s = np.asarray(sq_norms, dtype=float)
    if s.size < 2:
        raise ValueError("the ratio test needs the two best squared norms")
    if s[0] <= 0.0:
        return True
    return bool(s[1] / s[0] >= threshold)


def bootstrap_failure_rate(d) -> float:
    """Upper bound on the probability that integer least squares picks a wrong integer vector:
    P_fail = 1 - prod_i (2 Phi(1 / (2 sqrt(d_i))) - 1), with d_i the conditional variances of the
    decorrelated ambiguities [cycles^2] (LambdaCandidates.d). This is the success rate of integer
    bootstrapping, a sharp lower bound on that of integer least squares (Teunissen 1999): it comes
    from the model (Q_a) alone, before the data are looked at."""
    from scipy.special import erf
    d = np.asarray(d, dtype=float)
    if d.ndim != 1 or d.size == 0 or not np.all(d > 0):
        raise ValueError(f"d must be a non-empty vector of positive conditional variances, got {d!r}")
    p_success = np.prod(erf(1.0 / (2.0 * np.sqrt(2.0 * d))))  # 2 Phi(x) - 1 = erf(x / sqrt 2)
    return float(1.0 - p_success)
