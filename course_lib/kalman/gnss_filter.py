"""The GNSS EKF of the course: pseudorange (and Doppler) updates on a constant-velocity model
(floor 2b, estimators). Derived and compared with WLS in notebooks/09_kalman_filter.ipynb; the same
filter runs in notebooks 11, 13 and 14 and in benchmarks/.

State (contract order) x = [p (ECEF m, 3), v (ECEF m/s, 3), b_1..b_ns (m), d (m/s)] with one clock
bias per constellation in `meas.systems` and one common clock drift.

The filter is the class GnssEkf, one method per step (initialize, predict, absorb_clock_jump,
update, run), on course_lib.kalman.ExtendedKalmanFilter's public steps (kalman/filters.py); gnss_ekf(meas, ...) runs it.
Its model is a course_lib.process.GnssMotionModel, the object the factor graph reads too
(fgo.GnssFgoConfig is one), so the EKF and the FGO share one motion, clock and noise model.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field, fields

import numpy as np

from .. import gnss, robust
from .._validate import positive
from ..optim import Status
from ..process import GnssMotionModel
from ..robust import CauchyLike
from .filters import ExtendedKalmanFilter, chi2_gate, rts_smoother

__all__ = ["GnssEkf", "GnssEkfResult", "gnss_ekf", "GATINGS", "EPOCH_STATUS"]

GATINGS = (None, "reject", "inflate")
"""The historic `gating` spellings: None (no robustness), "reject" (the hard chi-square gate),
"inflate" (robust.CauchyLike of width sqrt(chi2_gate(gate_probability)))."""

EPOCH_STATUS = ("no fix", "init", "update", "predict", "reinit")

_LEGACY = object()   # gating not given


@dataclass
class GnssEkfResult:
    """Per-epoch output of the GNSS EKF (N epochs, state [p (3), v (3), b_1..b_ns, d], n = 7 + ns).

    x (N, n), cov (N, n, n) (also as P): state and covariance after each epoch's update (NaN before
        the first fix)
    epoch_status (N,): "no fix" (not initialised yet), "init" (first fix from WLS), "update" (at
        least one measurement used), "predict" (none usable or all gated out), "reinit" (restarted
        from WLS after the filter lost lock)
    n_pr_used, n_pr_rejected, n_prr_used, n_prr_rejected (N,): pseudoranges and rates used at full
        weight / gated out or down-weighted by the robust loss
    clock_reset (N,) bool: a receiver clock jump was detected and absorbed at that epoch
    F, Q (N, n, n): transition and process noise that predicted epoch k from epoch k-1 (NaN where
        the state was (re)initialised), what rts_smoother needs
    iterations (N,): passes of the (iterated) update at each epoch
    systems (ns,): constellation codes of the clock biases, in state order; config: the settings.
    converged / status / message: Status.CONVERGED when every epoch's update ended by its rule
        (always for the plain EKF), MAX_ITER when an iterated update hit its limit somewhere,
        TOO_FEW_MEASUREMENTS when no epoch could be initialised.
    """

    t_s: np.ndarray
    x: np.ndarray
    cov: np.ndarray
    epoch_status: np.ndarray
    n_pr_used: np.ndarray
    n_pr_rejected: np.ndarray
    n_prr_used: np.ndarray
    n_prr_rejected: np.ndarray
    clock_reset: np.ndarray
    F: np.ndarray
    Q: np.ndarray
    systems: np.ndarray
    config: dict = field(default_factory=dict)
    iterations: np.ndarray | None = None
    converged: bool = True
    status: Status = Status.CONVERGED
    message: str = ""

    @property
    def P(self) -> np.ndarray:
        """The covariances (the lecture's symbol; the same array as cov)."""
        return self.cov

    @property
    def n_systems(self) -> int:
        return int(self.systems.shape[0])

    @property
    def pos_ecef_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def vel_ecef_mps(self) -> np.ndarray:
        return self.x[:, 3:6]

    @property
    def clock_bias_m(self) -> np.ndarray:
        return self.x[:, 6:6 + self.n_systems]

    @property
    def clock_drift_mps(self) -> np.ndarray:
        return self.x[:, 6 + self.n_systems]

    @property
    def P_pos_ecef_m2(self) -> np.ndarray:
        return self.cov[:, 0:3, 0:3]

    def smooth(self) -> "GnssEkfResult":
        """Rauch-Tung-Striebel smoothing of this run (each stretch between (re)initialisations)."""
        x, P = self.x.copy(), self.cov.copy()
        starts = np.flatnonzero(np.isin(self.epoch_status, ("init", "reinit")))
        ends = np.append(starts[1:], self.x.shape[0])
        for a, b in zip(starts, ends):
            if b - a > 1:
                sm = rts_smoother(self.x[a:b], self.cov[a:b], self.F[a + 1:b], self.Q[a + 1:b])
                x[a:b], P[a:b] = sm.x, sm.cov
        out = GnssEkfResult(**{f.name: getattr(self, f.name) for f in fields(self)})
        out.x, out.cov, out.config = x, P, {**self.config, "smoothed": True}
        return out


class GnssEkf:
    """The GNSS EKF, one method per step. `GnssEkf(meas, model, ...).run()` is gnss_ekf(meas, model, ...).

    Process model (process.gnss_process_model): p += v dt, b_s += d dt; Q from the white
    acceleration of PSD accel_psd_h (East, North) and accel_psd_v (Up) rotated to ECEF at the first
    fix, and the clock model of process.clock_q; Q is multiplied by q_scale.
    Measurement models (course_lib.gnss): pseudorange h = r(p) + b_sys with the Sagnac term,
    H = [J_pos, 0, e_sys, 0]; pseudorange rate h = (v_sat - v).u + Sagnac + d, H = [J_pos, J_vel, 0, 1].
    R = r_scale * diag(sigma_pr_m^2, sigma_prr_mps^2) (the model's sigmas, or each row's own).
    All pseudoranges and rates of an epoch form one update.

    Robustness (course_lib.kalman.update_innovation): the model's loss / loss_k (Huber, Cauchy,
    CauchyLike ...) scales each measurement's noise by 1 / w(u), u = y / sqrt(S_ii); the model's
    gate_probability is the hard chi-square gate. `gating` is the historic spelling: "inflate"
    (CauchyLike, k = sqrt(chi2_gate(gate_probability))), "reject" (hard gate), None (neither);
    without a model and without gating the filter runs as gating="inflate", gate_probability=0.95.
    iterations > 1: the iterated EKF update (relinearized within the epoch, up to `iterations`
    passes, stopping when the state moves less than xtol_m).

    Clock jumps: if the median pseudorange innovation of a constellation exceeds clock_jump_m, that
    bias is moved by the median and its variance increased by its square before the update
    (receivers steer their clock by whole milliseconds, 300 km). If every pseudorange of
    `reinit_after` consecutive epochs is gated, the filter restarts from WLS (status "reinit").
    Initialisation: the first epoch that gnss.wls_epoch can solve gives p, b and their WLS
    covariance (position variances raised by init_sigma_floor_m^2); velocity and drift start at 0
    with init_sigma_vel_mps, init_sigma_drift_mps and the Doppler update of that epoch gives them;
    a constellation absent at that epoch starts at the mean bias of the others with init_sigma_isb_m.
    """

    def __init__(self, meas, model: GnssMotionModel | None = None, *, use_doppler: bool = True,
                 gating=_LEGACY, gate_probability: float | None = None, loss=None, loss_k=None,
                 iterations: int = 1, xtol_m: float = 1e-4, q_scale: float = 1.0, r_scale: float = 1.0,
                 clock_jump_m: float = 1000.0, reinit_after: int = 5, init_sigma_vel_mps: float = 30.0,
                 init_sigma_drift_mps: float = 100.0, init_sigma_isb_m: float = 1e4,
                 init_sigma_floor_m: float = 0.0, **model_fields):
        if not isinstance(meas, gnss.GnssMeasurements):
            raise TypeError(f"meas must be a course_lib.gnss.GnssMeasurements, got {type(meas).__name__}")
        self.meas = meas
        self.model = self._model(model, model_fields)
        self.gate, self.loss = self._robustness(model, gating, gate_probability, loss, loss_k)
        self.use_doppler = bool(use_doppler)
        self.q_scale, self.r_scale = positive("q_scale", q_scale), positive("r_scale", r_scale)
        self.clock_jump_m = positive("clock_jump_m", clock_jump_m)
        for name, v in (("init_sigma_vel_mps", init_sigma_vel_mps), ("init_sigma_drift_mps", init_sigma_drift_mps),
                        ("init_sigma_isb_m", init_sigma_isb_m), ("xtol_m", xtol_m)):
            positive(name, v)
        if int(reinit_after) < 1:
            raise ValueError(f"reinit_after must be at least 1 epoch, got {reinit_after!r}")
        if int(iterations) < 1:
            raise ValueError(f"iterations must be at least 1, got {iterations!r}")
        self.reinit_after, self.n_iter, self.xtol_m = int(reinit_after), int(iterations), float(xtol_m)
        self.init_sigmas = (init_sigma_vel_mps, init_sigma_drift_mps, init_sigma_isb_m, init_sigma_floor_m)
        self._prepare_rows()
        self.settings = dict(use_doppler=self.use_doppler, gating=None if gating is _LEGACY else gating,
                             loss=None if self.loss is None else repr(self.loss),
                             gate=self.gate, q_scale=self.q_scale, r_scale=self.r_scale, iterations=self.n_iter,
                             clock_jump_m=self.clock_jump_m, reinit_after=self.reinit_after,
                             init_sigma_floor_m=init_sigma_floor_m,
                             **{f.name: getattr(self.model, f.name) for f in fields(GnssMotionModel)
                                if f.name not in ("loss", "loss_k")})
        self.ekf = None
        self.psd_ecef = None
        self._cache: dict = {}

    # ---- configuration ---------------------------------------------------------------------
    @staticmethod
    def _model(model, overrides) -> GnssMotionModel:
        names = {f.name for f in fields(GnssMotionModel)}
        unknown = set(overrides) - names
        if unknown:
            raise TypeError(f"unknown argument(s) {sorted(unknown)}; model fields are {sorted(names)}")
        if model is None:
            model = GnssMotionModel()
        elif not isinstance(model, GnssMotionModel):
            raise TypeError(f"model must be a course_lib.process.GnssMotionModel (or fgo.GnssFgoConfig), "
                            f"got {type(model).__name__}")
        return model.motion_model().replace(**overrides) if overrides else model.motion_model()

    def _robustness(self, model, gating, gate_probability, loss, loss_k):
        """(hard gate threshold or None, robust loss or None) from the model and the arguments."""
        if gating is not _LEGACY:
            if gating not in GATINGS:
                raise ValueError(f"gating must be one of {GATINGS}, got {gating!r}")
            if loss is not None:
                raise ValueError("give either gating (historic) or loss=, not both")
        elif model is None and loss is None and self.model.loss is None and self.model.gate_probability is None:
            gating = "inflate"                                   # the historic default
        if gating is not _LEGACY:
            p = 0.95 if gate_probability is None else gate_probability
            if gating == "inflate":
                return None, CauchyLike(k=float(np.sqrt(chi2_gate(p))))
            return (chi2_gate(p) if gating == "reject" else None), None
        p = self.model.gate_probability if gate_probability is None else gate_probability
        lf = robust.kernel(loss, loss_k if loss_k is not None else self.model.loss_k) if loss is not None \
            else self.model.loss_fn()
        return (None if p is None else chi2_gate(p)), lf

    def _prepare_rows(self):
        """Validate the epochs and index the usable rows of every epoch (satellite state finite)."""
        meas = self.meas
        t, N = meas.t_s, meas.n_epochs
        if N > 1 and np.any(np.diff(t) <= 0):
            k = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ValueError(f"meas.t_s must increase strictly; epoch {k} is at {t[k]!r} s after {t[k - 1]!r} s")
        self.systems = meas.systems
        self.ns = int(self.systems.shape[0])
        if self.ns == 0:
            raise ValueError("meas has no measurement rows: nothing to filter")
        self.n = 7 + self.ns
        self.i_b, self.i_d = 6 + np.arange(self.ns), 6 + self.ns
        self.sys_idx = np.searchsorted(self.systems, meas.system)
        ok_sv = np.all(np.isfinite(meas.pos_sv_ecef_m), axis=1)
        ok_pr = np.isfinite(meas.pr_m) & ok_sv
        ok_prr = (np.isfinite(meas.prr_mps) & ok_sv & np.all(np.isfinite(meas.vel_sv_ecef_mps), axis=1)
                  if self.use_doppler else np.zeros(meas.n_rows, bool))
        sig_pr, sig_prr = self.model.sigmas(meas)
        for name, sig, ok in (("sigma_pr_m", sig_pr, ok_pr), ("sigma_prr_mps", sig_prr, ok_prr)):
            bad = ok & ~(np.isfinite(sig) & (sig > 0))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{name} must be positive and finite on every row used, got {sig[i]!r} at row {i} "
                                 f"(epoch {meas.epoch[i]})")
        self.var_pr, self.var_prr = self.r_scale * sig_pr ** 2, self.r_scale * sig_prr ** 2
        self.rows_pr, self.rows_prr = np.flatnonzero(ok_pr), np.flatnonzero(ok_prr)
        self.edges_pr = np.searchsorted(meas.epoch[self.rows_pr], np.arange(N + 1))     # rows of epoch k:
        self.edges_prr = np.searchsorted(meas.epoch[self.rows_prr], np.arange(N + 1))   # edges[k]:edges[k+1]

    def rows(self, k: int, with_pr: bool = True):
        """Rows of epoch k used by the update: (pseudorange rows, pseudorange-rate rows)."""
        r_pr = self.rows_pr[self.edges_pr[k]:self.edges_pr[k + 1]] if with_pr else self.rows_pr[:0]
        return r_pr, self.rows_prr[self.edges_prr[k]:self.edges_prr[k + 1]]

    # ---- the steps ---------------------------------------------------------------------------
    def initialize(self, k: int) -> bool:
        """Start (or restart) the filter from the WLS fix of epoch k; False if k is not solvable."""
        init = first_fix(self.meas, k, self.systems, *self.init_sigmas)
        if init is None:
            return False
        self.ekf = ExtendedKalmanFilter(*init)
        self.psd_ecef = self.model.accel_psd_ecef(self.ekf.x[0:3])
        self._cache.clear()
        return True

    def transition(self, dt_s: float) -> tuple:
        """(F, Q) over dt (Q scaled by q_scale; cached per dt: 1 Hz data reuse one)."""
        key = round(float(dt_s), 9)
        if key not in self._cache:
            F, Q = self.model.transition(dt_s, self.ns, self.psd_ecef)
            self._cache[key] = (F, self.q_scale * Q)
        return self._cache[key]

    def predict(self, dt_s: float) -> tuple:
        """The predict step over dt with the constant-velocity + clock model; returns (F, Q)."""
        F, Q = self.transition(dt_s)
        self.ekf.predict_to(F @ self.ekf.x, F, Q)
        return F, Q

    def measurement_model(self, r_pr, r_prr):
        """h(x) -> (z_hat, H) of the pseudoranges r_pr and rates r_prr, stacked in that order."""
        meas, n, m1, m2 = self.meas, self.n, r_pr.shape[0], r_prr.shape[0]
        s_pr = self.sys_idx[r_pr]

        def h(x):
            H = np.zeros((m1 + m2, n))
            z_hat = np.empty(m1 + m2)
            if m1:
                z_hat[:m1], H[:m1, 0:3] = gnss.pseudorange(x[0:3], x[self.i_b][s_pr], meas.pos_sv_ecef_m[r_pr])
                H[np.arange(m1), self.i_b[s_pr]] = 1.0
            if m2:
                z_hat[m1:], Jp, Jv = gnss.pseudorange_rate(x[0:3], x[3:6], x[self.i_d], meas.pos_sv_ecef_m[r_prr],
                                                           meas.vel_sv_ecef_mps[r_prr])
                H[m1:, 0:3], H[m1:, 3:6], H[m1:, self.i_d] = Jp, Jv, 1.0
            return z_hat, H

        return h

    def absorb_clock_jump(self, r_pr, y=None) -> bool:
        """A receiver clock jump: move each constellation's bias whose median pseudorange innovation
        exceeds clock_jump_m by that median, and raise its variance by its square. True if any.
        y: the pseudorange innovations z - h(x) at the current x, if already computed."""
        if r_pr.shape[0] == 0:
            return False
        x = self.ekf.x
        s_pr = self.sys_idx[r_pr]
        if y is None:
            rho, _ = gnss.pseudorange(x[0:3], x[self.i_b][s_pr], self.meas.pos_sv_ecef_m[r_pr])
            y = self.meas.pr_m[r_pr] - rho
        if np.abs(y).max() <= self.clock_jump_m:
            return False
        jumped = False
        for s in range(self.ns):             # a clock jump moves every pseudorange of the system
            sel = s_pr == s
            med = float(np.median(y[sel])) if sel.any() else 0.0
            if abs(med) > self.clock_jump_m:
                self.ekf.x[self.i_b[s]] += med
                self.ekf.P[self.i_b[s], self.i_b[s]] += med ** 2
                jumped = True
        return jumped

    def update(self, k: int, with_pr: bool = True) -> tuple:
        """The update with the pseudoranges (if with_pr) and rates of epoch k.

        Returns (counts (pr used, pr rejected, prr used, prr rejected), clock jump absorbed)."""
        r_pr, r_prr = self.rows(k, with_pr)
        m1, m2 = r_pr.shape[0], r_prr.shape[0]
        if m1 + m2 == 0:
            self.ekf.iterations = 0
            return (0, 0, 0, 0), False
        z = np.concatenate([self.meas.pr_m[r_pr], self.meas.prr_mps[r_prr]])
        R = np.concatenate([self.var_pr[r_pr], self.var_prr[r_prr]])        # the diagonal of R
        h = self.measurement_model(r_pr, r_prr)
        z_hat, H = h(self.ekf.x)                       # the model, once: clock-jump test and update
        jumped = self.absorb_clock_jump(r_pr, z[:m1] - z_hat[:m1])
        if self.n_iter > 1:
            self.ekf.update(z, h, R=np.diag(R), gate=self.gate, loss=self.loss, iterations=self.n_iter, xtol=self.xtol_m)
        else:   # the inputs were validated once, in _prepare_rows: the plain update step itself
            if jumped:
                z_hat, H = h(self.ekf.x)
            self.ekf.H = H
            self.ekf.update_innovation(z - z_hat, H, R, gate=self.gate, loss=self.loss)
            self.ekf.iterations = 1
        acc = self.ekf.accepted
        n_pr_ok, n_prr_ok = int(acc[:m1].sum()), int(acc[m1:].sum())
        return (n_pr_ok, m1 - n_pr_ok, n_prr_ok, m2 - n_prr_ok), jumped

    def run(self) -> GnssEkfResult:
        """Filter every epoch: initialize at the first solvable one, then predict and update."""
        meas, N, n = self.meas, self.meas.n_epochs, self.n
        t = meas.t_s
        X, PP = np.full((N, n), np.nan), np.full((N, n, n), np.nan)
        FF, QQ = np.full((N, n, n), np.nan), np.full((N, n, n), np.nan)
        status = np.full(N, "no fix", dtype=object)
        counts = np.zeros((4, N), dtype=np.int64)
        iters = np.zeros(N, np.int64)
        clock_reset = np.zeros(N, bool)
        n_lost, hit_limit = 0, 0
        for k in range(N):
            if self.ekf is None or n_lost >= self.reinit_after:
                first = self.ekf is None
                if self.initialize(k):
                    status[k] = "init" if first else "reinit"
                    n_lost = 0
                    c, _ = self.update(k, with_pr=False)    # the pseudoranges are in the WLS fix already
                    counts[:, k] += c
                    iters[k] = self.ekf.iterations
                    X[k], PP[k] = self.ekf.x, self.ekf.P
                    continue
                if self.ekf is None:
                    continue
            FF[k], QQ[k] = self.predict(t[k] - t[k - 1])
            c, clock_reset[k] = self.update(k)
            counts[:, k] += c
            iters[k] = self.ekf.iterations
            hit_limit += self.n_iter > 1 and iters[k] == self.n_iter
            status[k] = "update" if c[0] + c[2] else "predict"
            m_pr = c[0] + c[1]
            n_lost = n_lost + 1 if (m_pr and not c[0]) else 0     # every pseudorange gated or down-weighted
            X[k], PP[k] = self.ekf.x, self.ekf.P
        return self._result(X, PP, FF, QQ, status, counts, clock_reset, iters, hit_limit)

    def _result(self, X, PP, FF, QQ, status, counts, clock_reset, iters, hit_limit) -> GnssEkfResult:
        if not np.any(status != "no fix"):
            st, msg = Status.TOO_FEW_MEASUREMENTS, "no epoch could be solved by WLS: the filter never started"
        elif hit_limit:
            st, msg = Status.MAX_ITER, (f"the iterated update reached iterations={self.n_iter} without the step "
                                        f"falling below xtol_m={self.xtol_m:g} at {hit_limit} epoch(s)")
        else:
            st, msg = Status.CONVERGED, ("every epoch's update completed" if self.n_iter == 1 else
                                         f"every iterated update converged (step below xtol_m={self.xtol_m:g})")
        return GnssEkfResult(t_s=self.meas.t_s.copy(), x=X, cov=PP, epoch_status=status.astype(str),
                             n_pr_used=counts[0], n_pr_rejected=counts[1], n_prr_used=counts[2],
                             n_prr_rejected=counts[3], clock_reset=clock_reset, F=FF, Q=QQ,
                             systems=self.systems.copy(), config=self.settings, iterations=iters,
                             converged=st == Status.CONVERGED, status=st, message=msg)


def gnss_ekf(meas, model: GnssMotionModel | None = None, **kw) -> GnssEkfResult:
    """The GNSS EKF of the course on `meas` with `model` (process.GnssMotionModel, or the
    fgo.GnssFgoConfig the factor graph uses); keywords as GnssEkf (use_doppler, gating, loss,
    loss_k, gate_probability, iterations, q_scale, r_scale, clock_jump_m, reinit_after, init_sigma_*,
    and any GnssMotionModel field, e.g. accel_psd_h_m2ps3=1.0). Works on any GnssMeasurements
    (epochs with few or no satellites only predict)."""
    return GnssEkf(meas, model, **kw).run()


gnss_ekf.__signature__ = inspect.signature(GnssEkf.__init__).replace(
    parameters=list(inspect.signature(GnssEkf.__init__).parameters.values())[1:],
    return_annotation="GnssEkfResult")


def first_fix(meas, k, systems, sigma_vel, sigma_drift, sigma_isb, sigma_floor):
    """(x0, P0) at epoch k from course_lib.gnss.wls_epoch, or None when epoch k is not solvable.

    Position and the biases of the constellations seen come with the WLS covariance (position
    variances raised by sigma_floor^2); a constellation not seen starts at the mean of the others
    with sigma_isb; velocity and drift start at 0 with sigma_vel, sigma_drift (the Doppler update
    of the same epoch then gives them).
    """
    ns = systems.shape[0]
    n = 7 + ns
    try:
        fix = gnss.wls_epoch(meas, k)
    except gnss.GnssEpochError:
        return None
    x0 = np.zeros(n)
    P0 = np.zeros((n, n))
    seen = 6 + np.searchsorted(systems, fix.systems)
    idx = np.r_[0:3, seen]
    x0[idx] = fix.x
    P0[np.ix_(idx, idx)] = fix.Sigma_x
    missing = np.setdiff1d(6 + np.arange(ns), seen)
    x0[missing] = np.mean(fix.x[3:])
    P0[missing, missing] = sigma_isb ** 2
    P0[0:3, 0:3] += np.eye(3) * sigma_floor ** 2
    P0[3:6, 3:6] = np.eye(3) * sigma_vel ** 2
    P0[6 + ns, 6 + ns] = sigma_drift ** 2
    return x0, P0
