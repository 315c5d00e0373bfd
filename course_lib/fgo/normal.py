"""Banded normal equations of a factor graph (course_lib.fgo, floor 2b). Derived in
notebooks/12_factor_graphs.ipynb.

With the states ordered epoch by epoch every factor touches one or two consecutive epochs, so
J^T J is block-banded (bandwidth u about two state blocks) and is stored in LAPACK upper banded
form ab[u + i - j, j] = (J^T J)[i, j], shape (u + 1, n): the Gauss-Newton / LM step is a banded
Cholesky, O(N) in the number of epochs. KindPlan is the per-kind assembly plan the graph keeps
beside each FactorKind (rows with equal columns, one epoch's satellites, are summed in one
batched matmul before scattering into the band). A row may carry a coefficient c_i, giving
sum_i c_i v_i v_i^T: the IRLS weights w_i, or the kernel's curvature rho''(u_i) of a Newton step.
"""
from __future__ import annotations

import numpy as np

__all__ = ["KindPlan", "triu", "band_sum"]

_TRIU: dict = {}


def triu(m: int):
    """Cached np.triu_indices(m)."""
    if m not in _TRIU:
        _TRIU[m] = np.triu_indices(m)
    return _TRIU[m]


class KindPlan:
    """How one kind's Jacobian rows enter the band of J^T J (n unknowns, bandwidth u).

    pa, pb: upper-triangle pairs of the kind's m columns; starts: first row of each group of rows
    with equal columns; smax: the largest group; slot: each row's place in the zero-padded groups;
    band: flat band index of each group's pairs; constant: a linear kind without kernel, whose
    contribution to J^T J never changes (accumulated once by the graph)."""

    def __init__(self, kind, u: int, n: int):
        m = kind.cols.shape[1]
        self.pa, self.pb = triu(m)
        change = np.any(kind.cols[1:] != kind.cols[:-1], axis=1)
        self.starts = np.concatenate([[0], np.flatnonzero(change) + 1]).astype(np.int64)
        sizes = np.diff(np.append(self.starts, kind.n_rows))
        self.smax = int(sizes.max())
        group = np.repeat(np.arange(self.starts.size), sizes)
        self.slot = group * self.smax + (np.arange(kind.n_rows) - self.starts[group])
        cg = kind.cols[self.starts]
        self.band = ((u + cg[:, self.pa] - cg[:, self.pb]) * n + cg[:, self.pb]).ravel()
        self.constant = kind.linear and kind.loss is None

    def _grouped(self, vals: np.ndarray) -> np.ndarray:
        G, smax, m = self.starts.size, self.smax, vals.shape[1]
        if smax == 1:
            return vals.reshape(G, 1, m)
        V = np.zeros((G * smax, m))
        V[self.slot] = vals
        return V.reshape(G, smax, m)

    def products(self, vals: np.ndarray, coef: np.ndarray | None = None) -> np.ndarray:
        """Upper-triangle entries of sum_rows c v v^T over each group of rows with equal columns (G, P)
        (c = 1 without coef; coef (R,) may be negative).

        Rows are scattered into zero-padded groups (G, s_max, m) so that one batched matmul
        V^T V does the sums (much faster than scattering every row's outer product)."""
        V = self._grouped(vals)
        Vc = V if coef is None else self._grouped(vals * coef[:, None])
        return np.matmul(Vc.transpose(0, 2, 1), V)[:, self.pa, self.pb]

    def band_values(self, vals: np.ndarray, nb: int) -> np.ndarray:
        """This kind's contribution to the flat band (nb = (u + 1) n entries)."""
        return np.bincount(self.band, self.products(vals).ravel(), minlength=nb)


def band_sum(ab_const: np.ndarray, plans, vals, coefs) -> np.ndarray:
    """ab_const + sum over the non-constant kinds of sum_rows c v v^T, as a flat band ((u + 1) n,):
    plans, vals (R, m) and coefs (R,) or None per kind, in one scatter (np.bincount)."""
    idx, part = [], []
    for plan, v, c in zip(plans, vals, coefs):
        if not plan.constant:
            idx.append(plan.band)
            part.append(plan.products(v, c).ravel())
    if not idx:
        return ab_const.copy()
    return np.bincount(np.concatenate(idx), np.concatenate(part), minlength=ab_const.size) + ab_const
