#!/usr/bin/env python3
"""Grading throughput: the kit serial, the kit in parallel, and plain nbgrader serial, in one run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/grading.py [--n 10] [--jobs 2] [--json out.json]

Runs in the environment of `course.py grade` (.venv from environment.txt: no pytest needed). Builds
three identical temporary course directories from solutions/, with `--n` correct submissions of
Assignment 2 made from the release version (tools/grading_sample.py), and grades them: with plain
`nbgrader autograde` (in-process, its Execute and SaveAutoGrades: the kernel unsandboxed, marks from
displayed outputs), with tools/grade.py serially, and with tools/grade.py --jobs N (each submission in
its own bubblewrap sandbox, marks computed outside the kernel). Prints submissions per minute of each
side by side, and the parallel/serial ratio (goal: >= 1.7 with 2 jobs on 2 cores; a class of 200 in
under 10 minutes). Every run checks that each submission got its 42 automatic marks, and the two kit
runs that their CSVs are identical. `--json` writes {"rows": [{"grader", "jobs", "n", "seconds",
"submissions_per_min"}]}.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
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


def kit(root: Path, jobs: int) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), "autograde", A,
                           "--jobs", str(jobs)], capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    status = json.loads((root / "autograded" / f"{A}.grading-status.json").read_text())
    for sid, st in status.items():
        assert st["status"] == "graded" and sum(st["marks"].values()) == 42, (sid, st)
        assert st["sandbox"] == "bubblewrap", st["sandbox"]
    subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), "export", A,
                    str(root / "grades.csv")], check=True, capture_output=True)
    return seconds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10, help="correct submissions (default 10)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel jobs of the kit's second run (default 2)")
    ap.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    step = Steps()
    with tempfile.TemporaryDirectory(prefix="grading-bench-") as tmp:
        base = Path(tmp)
        roots = {name: _course(base, name, args.n) for name in ("plain", "serial", "parallel")}
        step(f"{args.n} submissions written three times; grading them with plain nbgrader")
        t0 = time.perf_counter()
        plain(roots["plain"], step)
        t_plain = time.perf_counter() - t0
        step("grading them with the kit, serially")
        t_serial = kit(roots["serial"], 1)
        step(f"grading them with the kit, --jobs {args.jobs}")
        t_par = kit(roots["parallel"], args.jobs)
        same = (roots["serial"] / "grades.csv").read_bytes() == (roots["parallel"] / "grades.csv").read_bytes()
        assert same, "the parallel run's CSV differs from the serial run's"
        step("done")
    rows = [dict(grader="kit", jobs=1, n=args.n, seconds=round(t_serial, 2)),
            dict(grader="kit", jobs=args.jobs, n=args.n, seconds=round(t_par, 2)),
            dict(grader="nbgrader", jobs=1, n=args.n, seconds=round(t_plain, 2))]
    for r in rows:
        r["submissions_per_min"] = round(60 * r["n"] / r["seconds"], 2)
    print(f"Grading throughput, {args.n} correct submissions of {A}, one run (CSV of both kit runs identical):")
    print(f"{'':34s} {'seconds':>9s} {'submissions/min':>16s}")
    for r, name in zip(rows, ("kit, serial (bubblewrap)", f"kit, --jobs {args.jobs} (bubblewrap)",
                              "plain nbgrader, serial (no sandbox)")):
        print(f"{name:34s} {r['seconds']:9.1f} {r['submissions_per_min']:16.2f}")
    print(f"kit parallel / kit serial: {rows[1]['submissions_per_min'] / rows[0]['submissions_per_min']:.2f} "
          f"(goal >= 1.7 with 2 jobs on 2 cores); kit serial / plain nbgrader: "
          f"{rows[0]['submissions_per_min'] / rows[2]['submissions_per_min']:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
