"""Every benchmark runs to its table in its smallest configuration: the scripts of benchmarks/ are
not imported by anything else, so without this a renamed field breaks one unnoticed. Each run is
a fresh process (as a maintainer runs it); it must exit 0, print its table on standard output and
a progress line with the elapsed time ("[   1.2 s] ...") per step on standard error. Figures are
not checked here: speed and accuracy are what the benchmarks themselves report."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROGRESS = re.compile(r"^\[\s*\d+\.\d s\] \S", re.M)

# (script and arguments, a line of its table, the shared-data parts it reads or None)
CASES = [
    (["kalman_ekf.py", "--repeat", "1"], "filterpy", None),
    (["scenarios_build.py"], "urban_canyon build", None),
    (["nist_lm.py", "--repeat", "1"], "LRE >= 6", ("nist_strd",)),
    (["rtk.py", "--no-canyon"], "RTK-EKF / RTKLIB time per epoch", ("real", "rtklib")),
    (["fgo_scaling.py", "--epochs", "600", "--runs", "1", "--solvers", "course_lib", "gtsam"],
     "600 epochs", None),
    (["grading.py", "--n", "1"], "kit parallel / kit serial", None),
    (["gnss_ins.py", "--epochs", "40", "--outages", "10"], "agreement kit vs GTSAM", None),
]


@pytest.mark.parametrize("args, expect, data", [
    pytest.param(*c, id=c[0][0], marks=[pytest.mark.data] if c[2] else []) for c in CASES])
def test_benchmark_runs(args, expect, data):
    if data is not None:
        from datapaths import require_data
        require_data(*data)
    if args[0] == "rtk.py":
        pytest.importorskip("pyrtklib", reason="RTKLIB's Python binding (environment-dev.txt) is not installed")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / args[0]), *args[1:]], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-3000:]
    assert expect in proc.stdout, proc.stdout[-1500:]
    assert PROGRESS.search(proc.stderr), f"no progress line on standard error:\n{proc.stderr[-1500:]}"
