"""The RTK factor graph on course_lib.fgo.FactorGraph: the DD carrier-phase and DD code factor kinds,
and the graph of any run of epochs, shared by the batch (course_lib.rtk.fgo) and the sliding
window (course_lib.rtk.window). Derived in notebooks/16_rtk_carrier_phase.ipynb.

State of epoch k: X_k = [p (3), v (3), a_1 .. a_S] (ECEF [m], [m/s], the SD ambiguities rover -
base [cycles] of the S satellites ever used, one slot each). Factors (r = h(x) - z, whitened):

    prior       X_k0[p, v] around the first DD code solution (sigma_pos0_m, sigma_vel0_mps)
    motion      W_k ([p; v]_{k+1} - F [p; v]_k)             constant velocity, white acceleration
    arc start   (a_s,k - a0) / sigma_amb0_cyc at the first epoch of every arc (code minus phase)
    ambiguity   (a_s,k+1 - a_s,k) / (q sqrt(dt))            inside an arc: the ambiguity is constant
                up to RTKLIB's random walk q = amb_rw_cyc (1e-4 cycles/sqrt(s), its prn[0]), the
                same model as the RTK-EKF's; no factor across a slip (a new arc)
    unused      a_s,k / 1 cycle where satellite s is not in use at epoch k (keeps the slot defined)
    DD phase    W_k [D (SD rho(p_k) + lambda a_k) - D lambda SD phi_k]
    DD code     W_k [D SD rho(p_k) - D SD P_k]                W_k^T W_k = R_k^{-1} (course_lib.rtk.fixing)

Each DD factor kind has one whitened row per DD, touching p_k and every ambiguity slot of epoch k
(the whitening mixes the DDs of one epoch). Robust kernels act through the weights per satellite of
course_lib.rtk.robust_sd_weights, which rebuild R_k: the caller reweights and rebuilds the kinds.
Every factor touches one or two consecutive epochs, so J^T J is block tridiagonal and
course_lib.fgo's banded solver applies unchanged.
"""
from __future__ import annotations

import numpy as np

from .. import fgo
from ..gnss import geometric_range
from .common import RtkConfig
from .fixing import dd_observation, robust_sd_weights
from .measurements import RtkMeasurements, dd_covariance, single_difference

__all__ = ["RtkGraph", "eval_dd", "block_marginals"]


def eval_dd(x, cols, data):
    """One whitened DD row per factor: r = sum_s w_s (rho(p, sat_s) - rho_base,s + lambda_s a_s - z_s)
    with w = (W_k D_k) row mapped to the ambiguity slots (0 for satellites not in use); Jacobian
    values on [p (3), a_1..a_S] (phase) or [p (3)] (code, lambda = 0)."""
    w, sv, lam = data["w"], data["sv"], data["lam"]
    R, S = w.shape
    p = x[cols[:, :3]]
    rng, J, _ = geometric_range(np.repeat(p, S, axis=0), sv.reshape(-1, 3))
    h = rng.reshape(R, S) - data["rho_base"]
    r = np.einsum("rs,rs->r", w, h - data["z"])
    vals = np.empty((R, cols.shape[1]))
    vals[:, :3] = np.einsum("rs,rsc->rc", w, J.reshape(R, S, 3))
    if cols.shape[1] > 3:
        a = x[cols[:, 3:]]
        r += np.einsum("rs,rs->r", w * lam, a)
        vals[:, 3:] = w * lam
    return r, vals


class RtkGraph:
    """Builds the RTK factor graph (module docstring) of epochs first..last as a fgo.FactorGraph.

    meas, cfg; use (N, S) bool, arc (N, S) int: the rows in use and their ambiguity arcs
    (course_lib.rtk.fgo.arcs_of); k0: the epoch of the start prior, p0 its DD code position;
    S_acc: the ECEF acceleration PSD (3, 3)."""

    def __init__(self, meas: RtkMeasurements, cfg: RtkConfig, use, arc, k0: int, p0, S_acc):
        self.m, self.cfg, self.use, self.arc, self.k0 = meas, cfg, use, arc, int(k0)
        self.p0, self.S_acc = np.asarray(p0, dtype=float), S_acc
        self.slots = np.flatnonzero(use.any(axis=0))             # satellites ever used, one slot each
        self.slot_of = np.full(meas.n_sv, -1, np.int64)
        self.slot_of[self.slots] = np.arange(self.slots.size)
        self.ns = int(self.slots.size)
        self.layout = fgo.StateLayout(n_sys=0, velocity=True, drift=False,
                                      extra=tuple(f"a_{meas.sv[s]}" for s in self.slots))
        self.nx = self.layout.nx
        lam = meas.wavelength_m
        self.cmc = (single_difference(meas.phase_rover_cyc, meas.phase_base_cyc)
                    - single_difference(meas.pr_rover_m, meas.pr_base_m) / lam[None, :])
        self.loss = cfg.loss_fn
        self.robust = self.loss.name != "L2"

    # ---- one epoch's DD model ---------------------------------------------------------------------
    def observation(self, k: int, X_k, weights=None):
        """(idx, obs, R_used, weights) of epoch k at state X_k (nx,), None when it has no DDs; with a
        kernel and weights=None the weights per satellite are computed at X_k."""
        idx = np.flatnonzero(self.use[k])
        if idx.size < 4:
            return None
        obs = dd_observation(self.m, k, idx, X_k[:3], X_k[6 + self.slot_of[idx]], sigma_phase_m=self.cfg.sigma_phase_m,
                             sigma_pr_m=self.cfg.sigma_pr_m)
        if obs.n_dd < 3:
            return None
        if not self.robust:
            return idx, obs, obs.R, None
        if weights is None:
            R, weights, _ = robust_sd_weights(obs, self.loss)
        else:
            R = np.array(obs.R)
            m = obs.n_dd
            R[:m, :m] = dd_covariance(obs.D, obs.sigma_sd_phase_m / np.sqrt(weights[0]))
            R[m:, m:] = dd_covariance(obs.D, obs.sigma_sd_pr_m / np.sqrt(weights[1]))
        return idx, obs, R, weights

    def weights_at(self, X, first: int, last: int) -> dict:
        """{epoch: weights per satellite} at the states X (last - first + 1, nx) (empty without kernel)."""
        if not self.robust:
            return {}
        out = {}
        for k in range(first, last + 1):
            o = self.observation(k, X[k - first])
            if o is not None:
                out[k] = o[3]
        return out

    # ---- the graph ------------------------------------------------------------------------------
    def graph(self, first: int, last: int, X, weights=None, *, start_prior: bool = True) -> fgo.FactorGraph:
        """The FactorGraph of epochs first..last (local epoch 0 = first), DD kinds linearized for
        their whitening at X (last - first + 1, nx) and the weights {epoch: weights} (kernel only)."""
        m, cfg, nx = self.m, self.cfg, self.nx
        n = last - first + 1
        G = fgo.FactorGraph(n, self.layout)
        if start_prior and first <= self.k0 <= last:
            G.add_prior(self.k0 - first, "posvel", np.r_[self.p0, 0.0, 0.0, 0.0],
                        np.array([cfg.sigma_pos0_m] * 3 + [cfg.sigma_vel0_mps] * 3) ** 2, name="start prior")
        if n > 1:
            G.add_constant_velocity(m.t_s[first:last + 1], self.S_acc)
        ks = np.arange(first, last + 1)
        arc = self.arc[first:last + 1][:, self.slots]
        # arc starts (within the window: the first epoch of the arc), unused slots
        # (arcs running into a window from before carry their information in its marginal prior;
        # at the start epoch k0 and before, every arc in use starts)
        before = np.full((1, self.ns), -1) if first <= self.k0 else self.arc[first - 1][self.slots][None, :]
        prev = np.vstack([before, arc[:-1]])
        kk, ss = np.nonzero((arc >= 0) & (arc != prev))
        sig0 = cfg.sigma_amb0_cyc
        self._unary(G, "arc start", kk, ss, self.cmc[ks[kk], self.slots[ss]], sig0)
        ku, su = np.nonzero(arc < 0)
        self._unary(G, "unused ambiguity", ku, su, np.zeros(ku.size), 1.0)
        # ambiguity continuity inside arcs
        same = (arc[1:] >= 0) & (arc[1:] == arc[:-1])
        kc, sc = np.nonzero(same)
        if kc.size:
            dt = np.diff(m.t_s[first:last + 1])[kc]
            inv = 1.0 / (cfg.amb_rw_cyc * np.sqrt(dt))
            cols = np.column_stack([kc * nx + 6 + sc, (kc + 1) * nx + 6 + sc])
            G.add_linear("ambiguity", cols, np.column_stack([-inv, inv]), np.zeros(kc.size), 1, epochs=kc)
        self._dd_kinds(G, first, last, X, weights or {})
        return G

    @staticmethod
    def _unary(G, name, k, s, mean, sigma):
        if k.size:
            cols = (k * G.nx + 6 + s)[:, None]
            G.add_linear(name, cols, np.full((k.size, 1), 1.0 / sigma), mean / sigma, 1, epochs=k)

    def _dd_kinds(self, G, first, last, X, weights):
        m, nx, S = self.m, self.nx, self.ns
        parts = {"DD phase": [], "DD code": []}
        for k in range(first, last + 1):
            o = self.observation(k, X[k - first], weights.get(k) if self.robust else None)
            if o is None:
                continue
            idx, obs, R, _ = o
            W = np.linalg.inv(np.linalg.cholesky(R))
            nd = obs.n_dd
            sl = self.slot_of[idx]
            lam = m.wavelength_m[idx]
            for name, rows, z, la in (
                    ("DD phase", slice(0, nd), lam * single_difference(m.phase_rover_cyc[k, idx], m.phase_base_cyc[k, idx]),
                     lam),
                    ("DD code", slice(nd, 2 * nd), single_difference(m.pr_rover_m[k, idx], m.pr_base_m[k, idx]),
                     np.zeros(idx.size))):
                WD = W[rows, rows] @ obs.D
                w, rb, zz, ll = (np.zeros((nd, S)) for _ in range(4))
                w[:, sl] = WD
                # slots not in use: weight 0, any finite satellite position
                sv = np.broadcast_to(m.pos_sv_rover_ecef_m[k, idx[0]], (nd, S, 3)).copy()
                sv[:, sl] = m.pos_sv_rover_ecef_m[k, idx]
                rb[:, sl] = geometric_range(m.base_pos_ecef_m, m.pos_sv_base_ecef_m[k, idx])[0]
                zz[:, sl] = z
                ll[:, sl] = la
                parts[name].append((k - first, w, sv, rb, zz, ll))
        for name, items in parts.items():
            if not items:
                continue
            kl = np.concatenate([np.full(it[1].shape[0], it[0]) for it in items])
            base = kl * nx
            cols = (np.column_stack([base, base + 1, base + 2] + [base + 6 + j for j in range(S)]) if name == "DD phase"
                    else np.column_stack([base, base + 1, base + 2]))
            data = dict(w=np.concatenate([it[1] for it in items]), sv=np.concatenate([it[2] for it in items]),
                        rho_base=np.concatenate([it[3] for it in items]), z=np.concatenate([it[4] for it in items]),
                        lam=np.concatenate([it[5] for it in items]))
            G.add_kind(name, cols, 1, eval_dd, data, epochs=kl)


def block_marginals(G: fgo.FactorGraph, x) -> np.ndarray:
    """(N, nx, nx) marginal covariance of every epoch's state block: the diagonal blocks of
    (J^T J)^{-1} at x, by the block-tridiagonal recursion (forward Schur complements
    S_k = A_k - B_{k-1}^T S_{k-1}^{-1} B_{k-1}, then backward
    Sigma_k = S_k^{-1} + S_k^{-1} B_k Sigma_{k+1} B_k^T S_k^{-1}: the RTS smoother's recursion on the
    information form), O(N nx^3). Every factor of an RTK graph touches one or two consecutive epochs."""
    ab = G.information_banded(x)
    u, n, N, nx = G.u, G.n, G.N, G.nx

    def block(r0, c0):
        i = np.arange(r0, r0 + nx)[:, None]
        j = np.arange(c0, c0 + nx)[None, :]
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        d = hi - lo
        out = np.zeros((nx, nx))
        ok = d <= u
        out[ok] = ab[(u - d)[ok], np.broadcast_to(hi, d.shape)[ok]]
        return out

    A = [block(k * nx, k * nx) for k in range(N)]
    B = [block(k * nx, (k + 1) * nx) for k in range(N - 1)]
    S_inv = []
    S = A[0]
    for k in range(N):
        if k:
            S = A[k] - B[k - 1].T @ S_inv[k - 1] @ B[k - 1]
        Si = np.linalg.inv(0.5 * (S + S.T))
        S_inv.append(Si)
    Sig = np.empty((N, nx, nx))
    Sig[N - 1] = S_inv[N - 1]
    for k in range(N - 2, -1, -1):
        G_k = S_inv[k] @ B[k]
        Sig[k] = S_inv[k] + G_k @ Sig[k + 1] @ G_k.T
    return 0.5 * (Sig + np.swapaxes(Sig, 1, 2))
