"""The EKF-vs-FGO experiments (floor 3): the paper's window table, the gain split and the
decomposition grid. Used by notebooks/13_ekf_vs_fgo.ipynb, notebooks/14_real_urban_canyon.ipynb
and benchmarks/ekf_vs_fgo.py, benchmarks/urban_canyon.py.

The studies take seconds to minutes. Where ``$COURSE_CACHE_DIR`` names a folder (the test run sets
one, so that a notebook's studies computed under nbval are read back by the browser's Run All and by
the library tests), each result is kept there, keyed by the study's arguments, the hash of
course_lib's source (:func:`library_version`) and the numpy and scipy versions: a changed input or
a changed library computes afresh. Without it (the default: benchmarks time real runs) every call
computes.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import inspect
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np
import scipy

from . import gnss
from .fgo import (ROBUST_CONFIG, FactorGraph, GnssFgoConfig, StateLayout, initial_states, sliding_window, solve,
                  solve_gnss)
from .kalman import gnss_ekf

__all__ = ["window_study", "gain_split", "epochwise_robust", "decomposition_grid", "paper_rows", "grid_model",
           "grid_json", "format_grid", "GRID_LOSSES", "GRID_K", "GRID_ESTIMATORS", "GRID_FIELDS", "cache_dir",
           "library_version"]

CACHE_ENV = "COURSE_CACHE_DIR"


# ---- the cache of the studies' results -------------------------------------------------------------

def cache_dir() -> Path | None:
    """The folder of the studies' cached results ($COURSE_CACHE_DIR/studies), or None (no cache)."""
    base = os.environ.get(CACHE_ENV, "").strip()
    return Path(base) / "studies" if base else None


def library_version(root=None) -> str:
    """SHA-256 of the library's source: every .py file under `root` (default: course_lib), by path.
    Read at each call (milliseconds), so an edited module is seen without a restart."""
    root = Path(__file__).resolve().parent if root is None else Path(root)
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        if "__pycache__" not in p.parts:
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _feed(h, obj) -> None:
    """Hash `obj` by value: scalars by exact repr, arrays by dtype, shape and bytes, containers and
    dataclasses by their items. Anything else raises TypeError (that call is not cached)."""
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, np.generic)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, np.ndarray):
        h.update(f"ndarray:{obj.dtype.str}:{obj.shape};".encode())
        if obj.dtype.hasobject:
            for x in obj.ravel():
                _feed(h, x)
        else:
            h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, (list, tuple)):
        h.update(f"{type(obj).__name__}[{len(obj)}];".encode())
        for x in obj:
            _feed(h, x)
    elif isinstance(obj, dict):
        h.update(f"dict[{len(obj)}];".encode())
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"{type(obj).__module__}.{type(obj).__qualname__};".encode())
        for f in dataclasses.fields(obj):
            _feed(h, f.name)
            _feed(h, getattr(obj, f.name))
    else:
        raise TypeError(f"cannot hash a {type(obj).__name__} by value")


@contextlib.contextmanager
def _exclusive(lock_path: Path):
    """One process at a time per result (the others wait, then read it); no lock without fcntl."""
    try:
        import fcntl
    except ImportError:  # Windows: two processes may both compute; the rename keeps the file whole
        yield
        return
    with open(lock_path, "ab") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _store(path: Path, value) -> None:
    """Write to a temporary file beside `path`, then rename: a reader sees all of it or nothing."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _cached(study):
    """The study, its result kept under cache_dir() (when set) by the key of its arguments (a
    `progress` callback excluded), library_version() and the numpy and scipy versions."""
    signature = inspect.signature(study)

    @functools.wraps(study)
    def cached_study(*args, **kwargs):
        folder = cache_dir()
        if folder is None:
            return study(*args, **kwargs)
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        h = hashlib.sha256()
        try:
            _feed(h, (study.__name__, {k: v for k, v in bound.arguments.items() if k != "progress"},
                      library_version(), np.__version__, scipy.__version__))
        except TypeError:
            return study(*args, **kwargs)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{study.__name__}-{h.hexdigest()[:40]}.pickle"
        with _exclusive(path.with_suffix(".lock")):
            try:
                with open(path, "rb") as f:
                    return pickle.load(f)
            except Exception:  # absent or damaged: computed and written again
                pass
            result = study(*args, **kwargs)
            _store(path, result)
            return result

    return cached_study


@_cached
def window_study(meas: gnss.GnssMeasurements, *, windows=(5, 10, 30), config: GnssFgoConfig | None = None,
                 lagged: bool = True, x0=None) -> dict:
    """Positions (N, 3) of the paper's window table: EKF, FGO window 1 with one iteration, window 1
    iterated, the given windows, and the batch; every FGO with `config` (default: Cauchy).

    lagged=True reports each epoch when it leaves the window (a fixed-lag smoother, as windowed FGO
    is used for smoothing); the causal (newest-state) estimates are returned under '... causal'.
    The EKF is kalman.gnss_ekf with its defaults (the same process and noise models)."""
    config = config or GnssFgoConfig(**ROBUST_CONFIG)
    out = {"EKF": gnss_ekf(meas).pos_ecef_m}
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else x0
    for label, W, it in [("FGO window 1, 1 iteration", 1, 1), ("FGO window 1, iterated", 1, 20)] + \
            [(f"FGO window {w}", w, 20) for w in windows]:
        s = sliding_window(meas, W, config, x0=X0, max_iter=it)
        out[label] = s.pos_lagged_ecef_m if lagged else s.pos_ecef_m
        if W > 1:
            out[label + " causal"] = s.pos_ecef_m
    out["FGO batch"] = solve_gnss(meas, config, x0=X0, covariance=False).pos_ecef_m
    return out


@_cached
def gain_split(meas: gnss.GnssMeasurements, *, config: GnssFgoConfig | None = None, x0=None,
               wls_result=None) -> dict:
    """Positions (N, 3) separating the two sources of FGO's gain over WLS:
    'WLS'; 'robust only' (robust kernel, no factor between epochs: epoch-by-epoch robust WLS);
    'time only' (motion, clock and Doppler factors, L2); 'robust + time' (the full graph)."""
    config = config or GnssFgoConfig(**ROBUST_CONFIG)
    layout = config.layout(meas)
    X0 = initial_states(meas, layout) if x0 is None else x0
    w = gnss.wls(meas) if wls_result is None else wls_result
    l2 = solve_gnss(meas, config.replace(loss=None), x0=X0, covariance=False)
    return {"WLS": w.pos_ecef_m,
            "robust only": epochwise_robust(meas, config, X0, layout),
            "time only": l2.pos_ecef_m,
            "robust + time": solve_gnss(meas, config, x0=l2.x, covariance=False, start_from_l2=False).pos_ecef_m}


def epochwise_robust(meas, config, X0, layout) -> np.ndarray:
    """Robust pseudorange-only estimate of every epoch on its own (no factor between epochs):
    epochs with fewer than 3 + (constellations seen) satellites are NaN; a constellation absent
    from an epoch gets a weak prior on its bias there."""
    lay = StateLayout(n_sys=layout.n_sys, velocity=False, drift=False, systems=layout.systems)
    N = meas.n_epochs
    usable = np.isfinite(meas.pr_m)
    n_sat = np.bincount(meas.epoch[usable], minlength=N)
    sys_seen = np.zeros((N, lay.n_sys), bool)
    s_idx = np.searchsorted(np.asarray(lay.systems), meas.system[usable])
    sys_seen[meas.epoch[usable], s_idx] = True
    ok = n_sat >= 3 + sys_seen.sum(axis=1)
    G = FactorGraph(N, lay)
    G.add_pseudorange(meas, rows=ok[meas.epoch], loss=config.loss_fn())
    X = np.zeros((N, lay.nx))
    X[:, 0:3] = X0[:, 0:3]
    X[:, lay.bias] = X0[:, layout.bias]
    for s in range(lay.n_sys):
        e = np.flatnonzero(~sys_seen[:, s] | ~ok)
        if e.size:
            G.add_prior(e, [lay.bias.start + s], X[e, lay.bias.start + s][:, None], 1e6, name=f"weak prior b{s}")
    e = np.flatnonzero(~ok)
    if e.size:
        G.add_prior(e, "pos", X[e, 0:3], 1e6, name="weak position prior")
    pos = solve(G, X, covariance=False).x[:, 0:3].copy()
    pos[~ok] = np.nan
    return pos


# ---- the decomposition grid (benchmarks/ekf_vs_fgo.py, benchmarks/urban_canyon.py) --------------

GRID_LOSSES = ("none", "huber", "cauchy", "gate")
"""Robustness of the grid: plain least squares, Huber, Cauchy (the same k on both sides) and the
EKF's hard chi-square gate (the factor graph has no hard gate: those cells are left out)."""

GRID_K = {"huber": 1.345, "cauchy": 2.3849}
"""Kernel widths of the grid, in sigmas of the whitened residual (EKF: of the innovation, y / sqrt(S_ii))."""

GRID_ESTIMATORS = ("EKF", "iterated EKF", "EKF + RTS", "sliding-window FGO", "batch FGO")

GRID_FIELDS = ("estimator", "loss", "window", "skip_s", "mean_m", "std_m", "max_m")
"""The keys of every grid row (benchmarks' --json: {"dataset": ..., "rows": [row, ...]})."""


def grid_model(loss: str, base=None, *, gate_probability: float = 0.95, k=None) -> GnssFgoConfig:
    """The configuration of one robustness column, shared by the EKF and the FGO of that column."""
    if loss not in GRID_LOSSES:
        raise ValueError(f"loss must be one of {GRID_LOSSES}, got {loss!r}")
    base = base or GnssFgoConfig()
    width = {**GRID_K, **(k or {})}
    if loss == "none":
        return base.replace(loss=None, loss_k=None, gate_probability=None)
    if loss == "gate":
        return base.replace(loss=None, loss_k=None, gate_probability=gate_probability)
    return base.replace(loss=loss, loss_k=width[loss], gate_probability=None)


def _stats_rows(estimator, loss, window, pos, meas, skips, first: int = 0) -> list:
    """Error statistics over the same epochs for every estimator: from epoch `first` (the filters'
    first fix; a smoother's estimates before it are not counted), and from skip_s seconds after it."""
    err = gnss.horizontal_errors_m(pos, meas.truth_pos_ecef_m)
    rows = []
    t = meas.t_s
    for s in skips:
        keep = (np.arange(meas.n_epochs) >= first) & (t - t[min(first, meas.n_epochs - 1)] >= s)
        st = gnss.error_stats(err[keep])
        rows.append(dict(estimator=estimator, loss=loss, window=window, skip_s=float(s),
                         mean_m=float(st["mean_m"]), std_m=float(st["std_m"]), max_m=float(st["max_m"])))
    return rows


@_cached
def decomposition_grid(meas, *, windows=(1, 5, 10, 30), losses=GRID_LOSSES, skip_s=(0.0, 20.0),
                       estimators=GRID_ESTIMATORS, base=None, gate_probability: float = 0.95,
                       iterations: int = 10, progress=None) -> list:
    """The EKF-vs-FGO decomposition on one drive: horizontal-error rows (GRID_FIELDS), one per
    estimator x robustness x window x start-up skip, every cell a run of the library.

    estimators: "EKF" (gnss_ekf, causal), "iterated EKF" (the same, `iterations` relinearizations
    per epoch: what iterative optimization buys inside a filter), "EKF + RTS" (its smoother: what
    batch data buys), "sliding-window FGO" (fgo.sliding_window of each length in `windows`, the
    estimate at the newest epoch: causal), "batch FGO" (fgo.solve_gnss, every epoch at once; a
    robust kernel started from the L2 solution). losses: GRID_LOSSES with the widths of GRID_K;
    "gate" runs only for the EKF family. base: the shared GnssFgoConfig (default: the kit's
    defaults); each column's model is grid_model(loss, base), passed to both estimators. skip_s:
    statistics over all epochs and over those at least this many seconds after the start (the
    start-up transient on its own); the start is the first epoch WLS can solve, where the filters
    start, so that every estimator is scored on the same epochs (a smoother's estimates before it
    are not counted). progress: optional callable(str) told what runs."""
    bad = set(estimators) - set(GRID_ESTIMATORS)
    if bad:
        raise ValueError(f"unknown estimator(s) {sorted(bad)}; choose from {GRID_ESTIMATORS}")
    say = progress or (lambda s: None)
    skips = tuple(float(s) for s in skip_s)
    rows = []
    X0 = initial_states(meas, (base or GnssFgoConfig()).layout(meas))
    first = gnss.first_solvable_epoch(meas)

    def stats(estimator, loss, window, pos):
        return _stats_rows(estimator, loss, window, pos, meas, skips, first)

    for loss in losses:
        model = grid_model(loss, base, gate_probability=gate_probability)
        if {"EKF", "EKF + RTS"} & set(estimators):
            say(f"EKF {loss}")
            ekf = gnss_ekf(meas, model)
            if "EKF" in estimators:
                rows += stats("EKF", loss, None, ekf.pos_ecef_m)
            if "EKF + RTS" in estimators:
                rows += stats("EKF + RTS", loss, None, ekf.smooth().pos_ecef_m)
        if "iterated EKF" in estimators:
            say(f"iterated EKF {loss}")
            rows += stats("iterated EKF", loss, None, gnss_ekf(meas, model, iterations=iterations).pos_ecef_m)
        if loss == "gate":
            continue
        if "sliding-window FGO" in estimators:
            for w in windows:
                say(f"sliding window {w} {loss}")
                rows += stats("sliding-window FGO", loss, int(w), sliding_window(meas, int(w), model, x0=X0).pos_ecef_m)
        if "batch FGO" in estimators:
            say(f"batch FGO {loss}")
            rows += stats("batch FGO", loss, None, solve_gnss(meas, model, x0=X0, covariance=False).pos_ecef_m)
    return rows


@_cached
def paper_rows(meas, *, skip_s=(0.0, 20.0)) -> list:
    """Wen & Hsu's (ICRA 2021, Table 1) configuration run by the library, labelled as such:
    the plain EKF (no gate, no kernel) and their FGO (pseudorange factors and Doppler-velocity
    between-factors on positions, L2), beside WLS. Epochs whose Doppler velocity cannot be solved
    (too few rates) get the velocity interpolated in time (fgo.initial_states), so their
    between-factor still ties the positions (without it a stretch of too few satellites leaves
    positions unobservable)."""
    skips = tuple(float(s) for s in skip_s)
    plain = grid_model("none")
    paper_fgo = GnssFgoConfig(motion="doppler_velocity", use_doppler=False)
    v_filled = initial_states(meas, GnssFgoConfig().layout(meas))[:, 3:6]
    first = gnss.first_solvable_epoch(meas)
    return (_stats_rows("paper configuration: WLS", "none", None, gnss.wls(meas).pos_ecef_m, meas, skips, first)
            + _stats_rows("paper configuration: EKF", "none", None, gnss_ekf(meas, plain).pos_ecef_m, meas, skips,
                          first)
            + _stats_rows("paper configuration: FGO", "none", None,
                          solve_gnss(meas, paper_fgo, covariance=False, vel_doppler_ecef_mps=v_filled).pos_ecef_m,
                          meas, skips, first))


def grid_json(dataset: str, rows: list) -> dict:
    """{"dataset": dataset, "rows": rows} after checking every row has exactly GRID_FIELDS."""
    for i, r in enumerate(rows):
        if tuple(sorted(r)) != tuple(sorted(GRID_FIELDS)):
            raise ValueError(f"grid row {i} has keys {sorted(r)}, expected {sorted(GRID_FIELDS)}")
    return {"dataset": str(dataset), "rows": list(rows)}


def format_grid(rows: list, *, spread: dict | None = None) -> str:
    """The grid as a text table: one line per (estimator, loss, window), mean / std / max for each
    skip; spread: optional {(estimator, loss, window, skip_s): (sd of mean, sd of std, sd of max)}."""
    skips = sorted({r["skip_s"] for r in rows})
    keys = list(dict.fromkeys((r["estimator"], r["loss"], r["window"]) for r in rows))
    by = {(r["estimator"], r["loss"], r["window"], r["skip_s"]): r for r in rows}
    head = f"{'estimator':30s}{'loss':8s}{'window':>7s}" + "".join(
        f"  | {'all epochs' if s == 0 else f'from {s:g} s':^26s}" for s in skips)
    sub = " " * 45 + "".join(f"  | {'mean':>8s}{'std':>9s}{'max':>9s}" for _ in skips)
    lines = [head, sub]
    for e, l, w in keys:
        cells = ""
        for s in skips:
            r = by.get((e, l, w, s))
            if r is None:
                cells += "  | " + " " * 26
                continue
            sp = (spread or {}).get((e, l, w, s))
            if sp is None:
                cells += f"  | {r['mean_m']:8.2f}{r['std_m']:9.2f}{r['max_m']:9.2f}"
            else:
                cells += f"  | {r['mean_m']:6.2f}±{sp[0]:<5.2f} {r['std_m']:5.2f}±{sp[1]:<5.2f} {r['max_m']:6.1f}±{sp[2]:<4.1f}"
        lines.append(f"{e:30s}{l:8s}{'' if w is None else w:>7}" + cells)
    return "\n".join(lines)
