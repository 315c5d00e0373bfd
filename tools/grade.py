#!/usr/bin/env python3
"""Instructor grading with nbgrader, in four steps (README.md, "For instructors: grading").

    python3 course.py grade release   assignment2                 # solutions/ -> exercises/ (+ gradebook)
    python3 course.py grade collect   assignment2 DOWNLOADS/      # -> submitted/<student>/assignment2/
    python3 course.py grade autograde assignment2                 # -> autograded/, gradebook.db
    python3 course.py grade export    assignment2 grades.csv      # per-question CSV gradebook

(or `.venv/bin/python tools/grade.py ...`). It drives nbgrader's own commands and API and adds what
nbgrader alone does not give an instructor:

- `release` always regenerates (nbgrader skips an existing release silently without --force);
- `autograde` grades each submission separately and records why one could not be graded (a kernel
  that died or could not be interrupted): nbgrader itself deletes such a submission's autograded
  copy and `nbgrader export` then shows 0.0, like a real zero;
- `export` writes one row per student: status ("graded", "awaiting manual grading" or "failed to
  grade: <why>"), the marks of each question, the total, the cells still to grade by hand, cells that
  timed out, and student code an instructor may want to look at (reloading modules, patching
  builtins, os._exit ...).

Submissions are never modified: nbgrader grades a copy in autograded/.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STATUS_NAME = "{assignment}.grading-status.json"  # kept in autograded/, beside the graded copies

# Student code worth a look: it can interfere with the checks or the grading kernel.
SUSPICIOUS = {
    r"\bimportlib\b|\breload\s*\(": "reloads or imports modules dynamically",
    r"\bsys\.modules\b": "touches sys.modules",
    r"\bbuiltins\b|__builtins__": "touches builtins",
    r"\bsetattr\s*\(|\bcourse_lib\.\w+\.\w+\s*=|\bchecks\.\w+\s*=": "assigns attributes of course_lib",
    r"\bcheck_assignment2\s*=|def\s+check_assignment2\b|\bassignment2_marks\b": "redefines a check",
    r"\bos\._exit\b|\bsys\.exit\b|\bsignal\b": "exits or handles signals",
}


def _course_env() -> None:
    # nbgrader runs `alembic` from PATH: make the environment's scripts visible even without activation.
    bindir = str(Path(sys.executable).parent)
    if bindir not in os.environ.get("PATH", "").split(os.pathsep):
        os.environ["PATH"] = bindir + os.pathsep + os.environ.get("PATH", "")


def _api(root: Path):
    from nbgrader.apps import NbGraderAPI
    from nbgrader.coursedir import CourseDirectory
    from traitlets.config.loader import PyFileConfigLoader

    config = PyFileConfigLoader("nbgrader_config.py", path=str(root)).load_config()
    config.CourseDirectory.root = str(root)
    coursedir = CourseDirectory(config=config)
    return NbGraderAPI(coursedir=coursedir, config=config), coursedir


def _nbgrader(root: Path, *args: str) -> int:
    _course_env()
    return subprocess.call([sys.executable, "-m", "nbgrader", *args], cwd=root)


# ------------------------------------------------------------------------------------------- release
def release(root: Path, assignment: str) -> int:
    """nbgrader generate_assignment --force: exercises/<assignment>/ and the gradebook's copy of the tests."""
    rc = _nbgrader(root, "generate_assignment", assignment, "--force")
    if rc == 0:
        print(f"grade.py: exercises/{assignment}/ regenerated from solutions/{assignment}/ "
              "(commit it; students get this version).")
    return rc


# ------------------------------------------------------------------------------------------- collect
def _student_id(name: str) -> str:
    sid = re.sub(r"[^A-Za-z0-9_.@-]+", "_", name).strip("._")
    if not sid:
        raise SystemExit(f"grade.py: cannot make a student id of {name!r}")
    return sid


def collect(root: Path, assignment: str, folder: Path) -> int:
    """Copy submissions into submitted/<student>/<assignment>/<assignment>.ipynb (the files are not changed).

    Accepted layouts of `folder`: <student>.ipynb, <student>/<anything>.ipynb (one notebook each), or
    <student>/<assignment>/<assignment>.ipynb.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise SystemExit(f"grade.py: {folder} is not a folder of submissions")
    found: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.suffix == ".ipynb" and p.is_file():
            found[_student_id(p.stem)] = p
        elif p.is_dir():
            nbs = [q for q in p.rglob("*.ipynb") if ".ipynb_checkpoints" not in q.parts]
            exact = [q for q in nbs if q.name == f"{assignment}.ipynb"]
            if len(exact) == 1 or len(nbs) == 1:
                found[_student_id(p.name)] = (exact or nbs)[0]
            elif nbs:
                print(f"grade.py: skipped {p}: {len(nbs)} notebooks and none named {assignment}.ipynb")
    for sid, src in found.items():
        dest = root / "submitted" / sid / assignment / f"{assignment}.ipynb"
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dest)
        print(f"grade.py: {src} -> {dest.relative_to(root)}")
    print(f"grade.py: {len(found)} submission(s) collected for {assignment}.")
    return 0 if found else 1


# ------------------------------------------------------------------------------------------- autograde
def _failure_reason(result: dict) -> str:
    text = (result.get("log") or "") + "\n" + (result.get("error") or "")
    if "DeadKernelError" in text or "Kernel died" in text:
        return "the kernel died while running the notebook (e.g. os._exit or a crash in student code)"
    if "became unresponsive" in text or "UnresponsiveKernelError" in text:
        return ("the kernel became unresponsive and could not be interrupted (a loop that ignores "
                "KeyboardInterrupt, or memory exhausted)")
    if "partial credit cannot be greater" in text:
        return "a test cell reported more marks than the cell is worth"
    errors = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("[INFO]")]
    exc = [ln.strip() for ln in errors if re.match(r"\s*[A-Za-z_.]*(Error|Exception)\b", ln)]
    return (exc[-1] if exc else (errors[-1].strip() if errors else "unknown error"))[:300]


def autograde(root: Path, assignment: str, students: list[str] | None = None) -> int:
    """nbgrader autograde of every submission (or `students`), recording failures and their reasons."""
    _course_env()
    api, coursedir = _api(root)
    submitted = sorted(p.parent.name for p in (root / "submitted").glob(f"*/{assignment}") if p.is_dir())
    todo = students or submitted
    if not todo:
        print(f"grade.py: no submissions in submitted/*/{assignment}/ (run `collect` first)")
        return 1
    status_path = root / "autograded" / STATUS_NAME.format(assignment=assignment)
    status = json.loads(status_path.read_text()) if status_path.exists() else {}
    n_failed = 0
    for sid in todo:
        result = api.autograde(assignment, sid, force=True, create=True)
        graded = (root / "autograded" / sid / assignment / f"{assignment}.ipynb").exists()
        if result.get("success") and graded:
            status[sid] = {"status": "graded"}
            print(f"grade.py: {sid}: autograded")
        else:
            n_failed += 1
            reason = _failure_reason(result)
            status[sid] = {"status": "failed", "reason": reason}
            print(f"grade.py: {sid}: FAILED TO GRADE: {reason}")
    status_path.parent.mkdir(parents=True, exist_ok=True)
    status_path.write_text(json.dumps(status, indent=1, sort_keys=True) + "\n")
    print(f"grade.py: {len(todo) - n_failed} graded, {n_failed} failed to grade; status in "
          f"{status_path.relative_to(root)}")
    return 0


# ------------------------------------------------------------------------------------------- export
def _label(grade_id: str) -> str:
    """q1_2 -> Q1(2); q1_2_answer -> Q1(2) answer."""
    m = re.fullmatch(r"q(\d+)_(\d+)(_answer)?", grade_id)
    if not m:
        return grade_id
    return f"Q{m.group(1)}({m.group(2)})" + (" answer" if m.group(3) else "")


def _notes_of(autograded_nb: Path, labels: dict[str, str]) -> list[str]:
    import nbformat

    notes = []
    nb = nbformat.read(autograded_nb, as_version=4)
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error" and out.get("ename") == "CellTimeoutError":
                gid = cell.metadata.get("nbgrader", {}).get("grade_id", cell.get("id", "?"))
                notes.append(f"cell {labels.get(gid, _label(gid))} timed out")
    return notes


def _suspicious_of(submitted_nb: Path) -> list[str]:
    import nbformat

    try:
        nb = nbformat.read(submitted_nb, as_version=4)
    except Exception as exc:  # an unreadable file is itself worth a note
        return [f"the notebook cannot be read ({type(exc).__name__})"]
    found = []
    for cell in nb.cells:
        if cell.cell_type != "code" or cell.metadata.get("nbgrader", {}).get("locked"):
            continue
        for pattern, what in SUSPICIOUS.items():
            if re.search(pattern, cell.source) and what not in found:
                found.append(what)
    return found


def export(root: Path, assignment: str, csv_path: Path) -> int:
    """Write the CSV gradebook: one row per submission, marks per question, status and notes."""
    from nbgrader.api import Gradebook, MissingEntry

    _course_env()
    _, coursedir = _api(root)
    status_path = root / "autograded" / STATUS_NAME.format(assignment=assignment)
    status = json.loads(status_path.read_text()) if status_path.exists() else {}
    with Gradebook(coursedir.db_url, coursedir.course_id) as gb:
        try:
            a = gb.find_assignment(assignment)
        except MissingEntry:
            raise SystemExit(f"grade.py: {assignment} is not in the gradebook: run `release {assignment}` first") from None
        cells = [(nb.name, c) for nb in a.notebooks for c in nb.grade_cells]
        labels = {c.name: _label(c.name) for _, c in cells}
        header = (["student_id", "status"] + [f"{labels[c.name]} [{c.max_score:g}]" for _, c in cells]
                  + ["total", "max", "awaiting_manual_grading", "notes"])
        max_total = sum(c.max_score for _, c in cells)
        students = sorted({p.parent.name for p in (root / "submitted").glob(f"*/{assignment}") if p.is_dir()}
                          | set(status))
        rows = []
        for sid in students:
            nb_name = cells[0][0] if cells else assignment
            graded_nb = root / "autograded" / sid / assignment / f"{nb_name}.ipynb"
            submitted_nb = root / "submitted" / sid / assignment / f"{nb_name}.ipynb"
            notes = [f"review: student code {w}" for w in _suspicious_of(submitted_nb)] if submitted_nb.exists() else []
            st = status.get(sid, {})
            if st.get("status") == "failed" or not graded_nb.exists():
                reason = st.get("reason") or ("not autograded (run `grade.py autograde` to grade it or to "
                                              "record why it fails)")
                rows.append([sid, f"failed to grade: {reason}"] + [""] * len(cells)
                            + ["", f"{max_total:g}", "", "; ".join(notes)])
                continue
            marks, pending, total = [], [], 0.0
            for nb_name_i, c in cells:
                try:
                    g = gb.find_grade(c.name, nb_name_i, assignment, sid)
                except MissingEntry:
                    marks.append("")
                    pending.append(labels[c.name])
                    continue
                if g.needs_manual_grade or g.score is None:
                    marks.append("")
                    pending.append(labels[c.name])
                else:
                    marks.append(f"{g.score:g}")
                    total += g.score
            notes = _notes_of(graded_nb, labels) + notes
            state = "awaiting manual grading" if pending else "graded"
            rows.append([sid, state] + marks + [f"{total:g}", f"{max_total:g}", "; ".join(pending),
                                               "; ".join(notes)])
    csv_path = Path(csv_path)
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    n_failed = sum(r[1].startswith("failed") for r in rows)
    print(f"grade.py: {len(rows)} student(s) written to {csv_path}"
          + (f"; {n_failed} FAILED TO GRADE (see the status column)" if n_failed else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="grade.py", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=ROOT, help="course directory (holds nbgrader_config.py)")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("release", help="regenerate exercises/<assignment> from solutions/ (always --force)")
    s.add_argument("assignment")
    s = sub.add_parser("collect", help="copy a folder of submissions into submitted/")
    s.add_argument("assignment")
    s.add_argument("folder", type=Path)
    s = sub.add_parser("autograde", help="autograde submissions, recording failures and why")
    s.add_argument("assignment")
    s.add_argument("students", nargs="*", help="only these students (default: all submitted)")
    s = sub.add_parser("export", help="write the CSV gradebook")
    s.add_argument("assignment")
    s.add_argument("csv", type=Path, nargs="?", default=Path("grades.csv"))
    args = ap.parse_args(argv)
    root = args.root.resolve()
    if not (root / "nbgrader_config.py").exists():
        raise SystemExit(f"grade.py: {root} has no nbgrader_config.py")
    if args.command == "release":
        return release(root, args.assignment)
    if args.command == "collect":
        return collect(root, args.assignment, args.folder)
    if args.command == "autograde":
        return autograde(root, args.assignment, args.students or None)
    return export(root, args.assignment, args.csv)


if __name__ == "__main__":
    sys.exit(main())
