"""course_lib.studies: the EKF-vs-FGO decomposition grid and the identities it rests on.

- L2 batch FGO equals the EKF + RTS smoother (the same model object on both sides): for a
  linear-Gaussian chain MAP by factor graph and RTS smoothing are the same estimate, and the GNSS
  models are nearly linear over the EKF's linearization error. Positions agree to 1 cm, on the
  simulated canyon and on the real TST drive (measured: 2e-5 m and 2e-3 m).
- The grid's rows and the benchmarks' --json follow the documented schema.
- The studies' cache ($COURSE_CACHE_DIR): a result is read back equal; a changed input or library
  source computes afresh; two processes at once compute once; a damaged entry is recomputed.
"""
from __future__ import annotations

import dataclasses
import io
import json
import os
import runpy
import shutil
import sys
import time
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from course_lib import fgo, kalman, scenarios, studies

ROOT = Path(__file__).resolve().parent.parent


def _l2_fgo_minus_rts(meas) -> float:
    model = studies.grid_model("none")
    smoothed = kalman.gnss_ekf(meas, model).smooth()
    batch = fgo.solve_gnss(meas, model, covariance=False)
    assert batch.converged, batch.message
    return float(np.linalg.norm(smoothed.pos_ecef_m - batch.pos_ecef_m, axis=1).max())


def test_l2_batch_fgo_equals_ekf_plus_rts_on_the_simulated_canyon():
    meas = scenarios.urban_canyon(duration_s=120.0).meas
    assert _l2_fgo_minus_rts(meas) < 0.01


@pytest.mark.data
def test_l2_batch_fgo_equals_ekf_plus_rts_on_the_real_drive(data_dir):
    from course_lib import datasets

    meas = datasets.load_urban_canyon(data_dir)
    assert _l2_fgo_minus_rts(meas) < 0.01


def test_grid_rows_cover_every_cell_with_the_schema():
    meas = scenarios.urban_canyon(duration_s=40.0).meas
    rows = studies.decomposition_grid(meas, windows=(1, 3))
    out = studies.grid_json("sim", rows)
    assert set(out) == {"dataset", "rows"}
    for r in out["rows"]:
        assert set(r) == set(studies.GRID_FIELDS)
        assert r["estimator"] in studies.GRID_ESTIMATORS and r["loss"] in studies.GRID_LOSSES
        assert (r["window"] is None) == (r["estimator"] != "sliding-window FGO")
        assert r["skip_s"] in (0.0, 20.0) and 0 <= r["mean_m"] <= r["max_m"] and r["std_m"] >= 0
    cells = {(r["estimator"], r["loss"], r["window"]) for r in rows}
    # 3 EKF-family estimators x 4 robustness columns, 2 windows + batch x 3 (no hard gate in FGO)
    assert len(cells) == 3 * 4 + 3 * 3 and len(rows) == 2 * len(cells)
    assert ("batch FGO", "gate", None) not in cells
    # window 1 without a kernel is the EKF (one Gauss-Newton step converges on a near-linear model)
    by = {(r["estimator"], r["loss"], r["window"], r["skip_s"]): r["mean_m"] for r in rows}
    assert by[("sliding-window FGO", "none", 1, 0.0)] == pytest.approx(by[("EKF", "none", None, 0.0)], abs=1e-3)
    with pytest.raises(ValueError, match="grid row 0 has keys"):
        studies.grid_json("sim", [{"estimator": "EKF"}])
    with pytest.raises(ValueError, match="loss must be one of"):
        studies.grid_model("tukey")


def test_benchmark_json_schema(monkeypatch):
    """benchmarks/ekf_vs_fgo.py --json on one short seed: {"dataset", "rows", "spread", "seeds"}."""
    monkeypatch.setattr(sys, "argv", ["ekf_vs_fgo.py", "--json", "--seeds", "3", "--duration", "30",
                                      "--windows", "1", "2"])
    buf = io.StringIO()
    with redirect_stdout(buf), pytest.raises(SystemExit) as done:
        runpy.run_path(str(ROOT / "benchmarks" / "ekf_vs_fgo.py"), run_name="__main__")
    assert done.value.code == 0
    out = json.loads(buf.getvalue())
    assert {"dataset", "rows", "spread", "seeds"} <= set(out) and out["seeds"] == [3]
    assert len(out["rows"]) == len(out["spread"]) > 0
    for r in out["rows"] + out["spread"]:
        assert set(r) == set(studies.GRID_FIELDS)
    assert any(r["estimator"] == "paper configuration: EKF" for r in out["rows"])
    assert all(s["mean_m"] == 0.0 for s in out["spread"])          # one seed: no spread


# ---- the cache of the studies ($COURSE_CACHE_DIR) ------------------------------------------------

def _small_grid(meas, said):
    return studies.decomposition_grid(meas, losses=("none",), estimators=("EKF", "batch FGO"), skip_s=(0.0,),
                                      progress=said.append)


@pytest.fixture(scope="module")
def short_canyon():
    return scenarios.urban_canyon(duration_s=20.0).meas


def test_a_study_is_computed_once_then_read_back_equal(short_canyon, tmp_path, monkeypatch):
    monkeypatch.setenv("COURSE_CACHE_DIR", str(tmp_path))
    first, again = [], []
    rows = _small_grid(short_canyon, first)
    assert first, "the first call did not compute"
    assert _small_grid(short_canyon, again) == rows and again == [], "the second call computed again"
    assert len(list((tmp_path / "studies").glob("decomposition_grid-*.pickle"))) == 1
    assert not list((tmp_path / "studies").glob("*.tmp"))
    # array results come back bit for bit
    X0 = fgo.initial_states(short_canyon, fgo.GnssFgoConfig().layout(short_canyon))
    a = studies.window_study(short_canyon, windows=(), x0=X0)
    b = studies.window_study(short_canyon, windows=(), x0=X0)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def test_a_changed_input_misses_the_cache(short_canyon, tmp_path, monkeypatch):
    monkeypatch.setenv("COURSE_CACHE_DIR", str(tmp_path))
    _small_grid(short_canyon, [])
    moved = dataclasses.replace(short_canyon, pr_m=short_canyon.pr_m + np.where(np.arange(short_canyon.n_rows) == 0, 1e-6, 0))
    said = []
    _small_grid(moved, said)
    assert said, "a pseudorange changed by 1 um was answered from the cache"
    said = []
    studies.decomposition_grid(short_canyon, losses=("none",), estimators=("EKF", "batch FGO"), skip_s=(0.0, 10.0),
                               progress=said.append)
    assert said, "another keyword argument was answered from the cache"


def test_a_changed_library_source_misses_the_cache(short_canyon, tmp_path, monkeypatch):
    """The key holds the hash of course_lib's source: any edit of any module changes it."""
    copy = tmp_path / "course_lib"
    shutil.copytree(ROOT / "course_lib", copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = studies.library_version(copy)
    assert before == studies.library_version(copy) and len(before) == 64
    with open(copy / "fgo" / "solve.py", "a") as f:
        f.write("\n# an edit\n")
    assert studies.library_version(copy) != before
    assert studies.library_version() == studies.library_version(ROOT / "course_lib")

    monkeypatch.setenv("COURSE_CACHE_DIR", str(tmp_path / "cache"))
    _small_grid(short_canyon, [])
    monkeypatch.setattr(studies, "library_version", lambda root=None: "another library")
    said = []
    _small_grid(short_canyon, said)
    assert said, "a result of another library version was read back"


def test_without_a_cache_folder_every_call_computes_and_a_damaged_entry_is_recomputed(short_canyon, tmp_path,
                                                                                         monkeypatch):
    monkeypatch.delenv("COURSE_CACHE_DIR", raising=False)
    assert studies.cache_dir() is None
    for _ in range(2):
        said = []
        _small_grid(short_canyon, said)
        assert said
    monkeypatch.setenv("COURSE_CACHE_DIR", str(tmp_path))
    rows = _small_grid(short_canyon, [])
    (entry,) = (tmp_path / "studies").glob("decomposition_grid-*.pickle")
    entry.write_bytes(entry.read_bytes()[:20])          # a truncated file, as from a full disk
    said = []
    assert _small_grid(short_canyon, said) == rows and said
    said = []
    assert _small_grid(short_canyon, said) == rows and said == []


CONCURRENT = """
import json, os, sys, time
from pathlib import Path
from course_lib import scenarios, studies
meas = scenarios.urban_canyon(duration_s=20.0).meas
folder = Path(sys.argv[1])
(folder / f"ready-{sys.argv[2]}").touch()
while not (folder / "go").exists():
    time.sleep(0.01)
said = []
rows = studies.decomposition_grid(meas, losses=("none",), estimators=("EKF", "batch FGO"), skip_s=(0.0,),
                                      progress=said.append)
print(json.dumps({"computed": bool(said), "rows": rows}))
"""


def test_two_processes_at_once_compute_a_study_once(tmp_path):
    """Two processes asking for the same study at the same moment: one computes, the other waits
    for its file (written to a temporary name, then renamed) and reads it."""
    import subprocess

    if sys.platform == "win32":
        pytest.skip("no fcntl lock on Windows: there both may compute")
    env = {**os.environ, "COURSE_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(ROOT),
           "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", CONCURRENT, str(tmp_path), str(i)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"ready-{i}").exists() for i in range(2)):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs), \
            [p.communicate() for p in procs]
        time.sleep(0.01)
    (tmp_path / "go").touch()
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        outs.append(json.loads(out))
    assert sorted(o["computed"] for o in outs) == [False, True]
    assert outs[0]["rows"] == outs[1]["rows"]
    assert not list((tmp_path / "cache" / "studies").glob("*.tmp"))
