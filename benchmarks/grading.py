#!/usr/bin/env python3
"""Autograde time per submission: plain `nbgrader autograde` against the kit's grading, in one run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/grading.py [--n 10]

Builds two identical temporary course directories from solutions/, with `--n` correct submissions of
Assignment 2 made from the release version, and grades them: once with nbgrader's own autograde
(in-process, its Execute and SaveAutoGrades: the kernel unsandboxed, marks from displayed outputs),
once with tools/grade.py's (normalized notebook, kernel under bubblewrap where available, marks
computed outside the kernel). Per-submission wall time around each submission's autograde call (the
kit's is recorded by grade.py itself); prints median and max of both and their ratio. The target is a
kit median at most 1.5 x nbgrader's, sandbox included. Both runs also check that every submission got
its 42 auto-graded marks, so the comparison is between two gradings that work.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
A = "assignment2"
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # progress_lines, beside this file
from progress_lines import Steps  # noqa: E402


def _course(base: Path, name: str, n: int) -> Path:
    import nbformat
    from grading_sample import submission

    root = base / name
    root.mkdir()
    shutil.copytree(ROOT / "solutions", root / "solutions")
    shutil.copy(ROOT / "nbgrader_config.py", root / "nbgrader_config.py")
    subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), "release", A],
                   check=True, capture_output=True)
    for i in range(n):
        dest = root / "submitted" / f"student{i:02d}" / A / f"{A}.ipynb"
        dest.parent.mkdir(parents=True)
        nbformat.write(submission(), dest)
    return root


def plain(root: Path, step) -> list[float]:
    import grade
    from nbgrader.api import Gradebook

    grade.course_env()
    api, coursedir = grade.nbgrader_api(root)
    times = []
    students = sorted(p.name for p in (root / "submitted").iterdir())
    for sid in students:
        t0 = time.perf_counter()
        result = api.autograde(A, sid, force=True, create=True)
        times.append(time.perf_counter() - t0)
        step(f"plain nbgrader: {sid} graded in {times[-1]:.1f} s")
        assert result["success"], result.get("log", "")[-2000:]
    with Gradebook(coursedir.db_url) as gb:
        for sid in students:
            assert gb.find_submission(A, sid).score == 42, sid
    return times


def kit(root: Path) -> tuple[list[float], str]:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), "autograde", A],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    status = json.loads((root / "autograded" / f"{A}.grading-status.json").read_text())
    for sid, st in status.items():
        assert st["status"] == "graded" and sum(st["marks"].values()) == 42, (sid, st)
    sandbox = {st["sandbox"] for st in status.values()}
    return [st["seconds"] for st in status.values()], ", ".join(sorted(sandbox))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10, help="correct submissions (default 10)")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    step = Steps()
    with tempfile.TemporaryDirectory(prefix="grading-bench-") as tmp:
        base = Path(tmp)
        plain_root, kit_root = _course(base, "plain", args.n), _course(base, "kit", args.n)
        step(f"{args.n} submissions written twice; grading them with plain nbgrader")
        t_plain = plain(plain_root, step)
        step("grading them with the kit (tools/grade.py autograde)")
        t_kit, sandbox = kit(kit_root)
        step("done")
    rows = [("nbgrader autograde (plain)", t_plain), (f"kit grading (kernel: {sandbox})", t_kit)]
    print(f"Autograde time per submission, {args.n} correct submissions of {A}, one run:")
    print(f"{'':38s} {'median [s]':>10s} {'max [s]':>9s}")
    for name, t in rows:
        print(f"{name:38s} {statistics.median(t):10.2f} {max(t):9.2f}")
    ratio = statistics.median(t_kit) / statistics.median(t_plain)
    print(f"ratio of medians kit / plain: {ratio:.2f} (target <= 1.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
