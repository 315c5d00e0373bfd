#!/usr/bin/env python3
"""Instructor grading with nbgrader (README.md, "For instructors: grading").

    python3 course.py grade release   assignment2                 # solutions/ -> exercises/ (+ gradebook)
    python3 course.py grade collect   assignment2 DOWNLOADS/      # -> submitted/<student id>/assignment2/
    python3 course.py grade autograde assignment2                 # sandboxed runs -> gradebook.db, autograded/
    python3 course.py grade mark      assignment2 ID "Q1(3)" 4    # a hand mark by command
    python3 course.py grade export    assignment2 grades.csv      # one row per entry of DOWNLOADS/
    python3 course.py grade feedback  assignment2                 # feedback/<id>/assignment2/assignment2.html
    python3 course.py grade lab [--port N] [--ip IP] [--no-browser]  # the instructor's JupyterLab (formgrader)

(or `.venv/bin/python tools/grade.py ...`). nbgrader keeps what it is good at (release, gradebook,
formgrader); what it cannot give an instructor is added here:

- `collect` turns every entry of an LMS download into one student with a stable, collision-free id,
  the readable name (also given to the formgrader) and the LMS's own name, or a status saying why
  there is nothing to grade;
- `autograde` grades only in the sandbox (tools/grading_sandbox.py; `--install-sandbox` or CI=true
  installs bubblewrap, `--no-sandbox` grades anyway and says so on every row); the hidden tests only
  record the answer variables, and the marks are computed here from the assignment's key
  (tools/grading_verdicts.py), then written to the gradebook. A submission whose cells kill the kernel
  or ignore the interrupt loses only those parts; one that raised is reported with the exception.
- hand marks (formgrader or `mark`) are kept with their time and origin (tools/grading_marks.py);
  nothing a submission writes counts as a mark;
- `export` writes one row per entry: status, marks per question, total, written answers still to mark,
  hand marks with both figures, the sandbox, and notes; `feedback` one page per student from the same
  marks (tools/grading_feedback.py).

The download folder and submitted/ are only ever read (after `collect` wrote submitted/).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import re
import selectors
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
STATUS_NAME = "{assignment}.grading-status.json"   # in autograded/, beside the graded copies
MANIFEST_NAME = "{assignment}.collected.json"       # in autograded/: what `collect` found in the download


def _quiet_gradebook_warnings() -> None:
    # nbgrader 0.9.6's gradebook triggers SQLAlchemy's autoflush SAWarning on every submission it adds
    # (nbgrader/api.py, harmless: the objects are added just after); silenced for nbgrader's code only.
    import warnings

    warnings.filterwarnings("ignore", message=r".*not in session, add operation along", module="nbgrader")
    warnings.filterwarnings("ignore", message=r".*not in session, add operation along")


def course_env() -> None:
    _quiet_gradebook_warnings()
    # nbgrader runs `alembic` from PATH: make the environment's scripts visible even without activation.
    bindir = str(Path(sys.executable).parent)
    if bindir not in os.environ.get("PATH", "").split(os.pathsep):
        os.environ["PATH"] = bindir + os.pathsep + os.environ.get("PATH", "")


def _config(root: Path):
    from traitlets.config.loader import PyFileConfigLoader

    config = PyFileConfigLoader("nbgrader_config.py", path=str(root)).load_config()
    config.CourseDirectory.root = str(root)
    return config


def nbgrader_api(root: Path, config=None):
    from nbgrader.apps import NbGraderAPI
    from nbgrader.coursedir import CourseDirectory

    config = config or _config(root)
    coursedir = CourseDirectory(config=config)
    return NbGraderAPI(coursedir=coursedir, config=config), coursedir


def _nbgrader(root: Path, *args: str) -> int:
    course_env()
    return subprocess.call([sys.executable, "-m", "nbgrader", *args], cwd=root)


def _records(root: Path, name: str, assignment: str) -> Path:
    return root / "autograded" / name.format(assignment=assignment)


def _load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def _save(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n", encoding="utf-8")


# ------------------------------------------------------------------------------------------- release
def release(root: Path, assignment: str) -> int:
    """nbgrader generate_assignment --force: exercises/<assignment>/ and the gradebook's copy of the tests."""
    rc = _nbgrader(root, "generate_assignment", assignment, "--force")
    if rc == 0:
        print(f"grade.py: exercises/{assignment}/ regenerated from solutions/{assignment}/ "
              "(commit it; students get this version).")
    return rc


# ------------------------------------------------------------------------------------------- collect
def collect(root: Path, assignment: str, folder: Path) -> int:
    """Copy each entry's notebook to submitted/<id>/<assignment>/<assignment>.ipynb; record every entry."""
    from grading_collect import scan

    folder = Path(folder).resolve()
    if not folder.is_dir():
        raise SystemExit(f"grade.py: {folder} is not a folder of submissions")
    manifest_path = _records(root, MANIFEST_NAME, assignment)
    manifest = _load(manifest_path)
    entries = scan(folder, assignment)
    for e in entries:
        if e.notebook:
            dest = root / "submitted" / e.student_id / assignment / f"{assignment}.ipynb"
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(e.notebook, dest)
        manifest[e.student_id] = dict(e.to_json(), download=str(folder))
        shown = f"{e.lms_name} -> {e.student_id}"
        print(f"grade.py: {shown}: {e.problem or 'collected'}" + "".join(f"; {n}" for n in e.notes))
    _save(manifest_path, manifest)
    _names_to_gradebook(root, entries)
    n_ok = sum(1 for e in entries if e.notebook and not e.problem)
    print(f"grade.py: {len(entries)} entries, {n_ok} notebook(s) to grade, {len(entries) - n_ok} with a problem "
          f"(each gets its row in the export).")
    return 0 if entries else 1


def _names_to_gradebook(root: Path, entries) -> None:
    """The formgrader shows the students' names as the LMS folder gives them."""
    from nbgrader.api import Gradebook

    _, coursedir = nbgrader_api(root)
    with Gradebook(coursedir.db_url, coursedir.course_id) as gb:
        for e in entries:
            first, _, last = e.name.rpartition(" ")
            gb.update_or_create_student(e.student_id, first_name=first or last, last_name=last if first else "")


# ------------------------------------------------------------------------------------------- sandbox
def ensure_sandbox(install: bool) -> str:
    """'' when kernels can be sandboxed (installing bubblewrap first when `install`); else one line."""
    from grading_sandbox import install_bubblewrap, install_command, sandbox_problem

    why = sandbox_problem()
    if why and install:
        install_bubblewrap()
        why = sandbox_problem()
    if why:
        return (f"grade.py: not grading: {why}, and submissions are graded only in a sandbox. Install it with "
                f"`{install_command()}` (or `python3 course.py grade --install-sandbox ...`), or grade unsandboxed "
                "with --no-sandbox (every row then says so).")
    return ""


# ------------------------------------------------------------------------------------------- autograde
def _failure_reason(result: dict) -> str:
    text = (result.get("log") or "") + "\n" + (result.get("error") or "")
    errors = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("[INFO]")]
    exc = [ln.strip() for ln in errors if re.match(r"\s*[A-Za-z_.]*(Error|Exception)\b", ln)]
    return "nbgrader could not process the notebook: " + (exc[-1] if exc else (errors[-1].strip() if errors
                                                                                  else "unknown error"))[:300]


def autograde(root: Path, assignment: str, students: list[str] | None = None, *, sandbox: bool = True,
              install: bool = False, jobs: int = 1, worker_out: Path | None = None) -> int:
    """Grade every collected submission (or `students`); record marks, notes and failures with reasons.

    `jobs` > 1 grades in that many worker processes, each submission in its own sandbox; the records
    are merged here, so the CSV is the serial run's. A worker (`worker_out`) writes its records there."""
    from grading_collect import notebook_json_problem
    from grading_marks import Ledger
    from grading_run import KitGrades, Normalize, SandboxedExecute, Session
    from nbconvert.preprocessors import ClearMetadataPreprocessor
    from nbgrader.preprocessors import (AssignLatePenalties, CheckCellMetadata, ClearOutput, DeduplicateIds,
                                        IgnorePattern, LimitOutput, OverwriteCells, OverwriteKernelspec)

    course_env()
    if sandbox:
        refusal = ensure_sandbox(install)
        if refusal:
            print(refusal)
            return 3
    config = _config(root)
    config.Autograde.sanitize_preprocessors = [Normalize, ClearOutput, DeduplicateIds, OverwriteKernelspec,
                                               OverwriteCells, CheckCellMetadata]
    config.Autograde.autograde_preprocessors = [SandboxedExecute, IgnorePattern, ClearMetadataPreprocessor,
                                                LimitOutput, KitGrades, AssignLatePenalties, CheckCellMetadata]
    api, coursedir = nbgrader_api(root, config)
    submitted = sorted(p.parent.name for p in (root / "submitted").glob(f"*/{assignment}") if p.is_dir())
    todo = students or submitted
    if not todo:
        print(f"grade.py: no submissions in submitted/*/{assignment}/ (run `collect` first)")
        return 1
    status_path = _records(root, STATUS_NAME, assignment)
    status = _load(status_path)
    if jobs > 1 and len(todo) > 1 and worker_out is None:
        if not sandbox:
            print("grade.py: --jobs needs the sandbox (without it a submission could write another's marks): "
                  "grading one at a time")
        else:
            return _parallel(root, assignment, todo, jobs, status, status_path, install)
    release_dir = Path(coursedir.format_path(coursedir.release_directory, ".", assignment))
    source_dir = Path(coursedir.format_path(coursedir.source_directory, ".", assignment))
    timeout = float(config.Execute.timeout) if "timeout" in config.Execute else 30.0
    kit = config.get("CourseKit", {})
    limits = (int(kit.get("memory_mb", 2048)), int(kit.get("cpu_s", 600)), int(kit.get("file_mb", 64)))
    ledger = Ledger(root, assignment, coursedir.db_url)
    if worker_out is None:
        ledger.sweep()  # formgrader marks given since the last run, before any submission runs
    else:  # the other workers' automatic marks are theirs to write; hand marks are still the ledger's
        ledger.restore_auto = False
    session = Session(root, assignment, release_dir, source_dir, timeout=timeout, sandbox=sandbox, limits=limits,
                      ledger=ledger)
    n_failed = 0
    ledger.snapshot()
    for k, sid in enumerate(todo, 1):
        nb_path = root / "submitted" / sid / assignment / f"{assignment}.ipynb"
        problem = notebook_json_problem(nb_path) if nb_path.exists() else "no notebook in submitted/"
        st = session.student(sid)
        t0 = time.perf_counter()
        if not problem:
            result = api.autograde(assignment, sid, force=True, create=True)
            ledger.snapshot()  # this student's new automatic marks: kept from here on
            graded = (root / "autograded" / sid / assignment / f"{assignment}.ipynb").exists()
            if not (result.get("success") and graded):
                problem = st.get("failure") or _failure_reason(result)
        entry = {"notes": st["notes"], "marks": {p: m for p, (m, _) in st["marks"].items()},
                 "messages": {p: msg for p, (_, msg) in st["marks"].items()},
                 "sandbox": "bubblewrap" if not session.why_not_sandboxed else f"not sandboxed: {session.why_not_sandboxed}",
                 "seconds": round(time.perf_counter() - t0, 3)}
        if problem:
            n_failed += 1
            entry.update(status="failed", reason=problem)
            print(f"grade.py: [{k}/{len(todo)}] {sid}: FAILED TO GRADE: {problem}", flush=True)
        else:
            entry.update(status="graded")
            print(f"grade.py: [{k}/{len(todo)}] {sid}: graded" + "".join(f"; {n}" for n in st["notes"]), flush=True)
        status[sid] = entry
    ledger.restore_gradebook()
    if worker_out is not None:
        _save(worker_out, {sid: status[sid] for sid in todo})
        return 0
    ledger.save()
    _save(status_path, status)
    print(f"grade.py: {len(todo) - n_failed} graded, {n_failed} failed to grade"
          + ("" if not session.why_not_sandboxed else f" (NOT sandboxed: {session.why_not_sandboxed})"))
    return 0


def _parallel(root: Path, assignment: str, todo: list[str], jobs: int, status: dict, status_path: Path,
              install: bool) -> int:
    """Grade `todo` in `jobs` worker processes (tools/grade.py autograde --worker), merge their records."""
    from grading_marks import Ledger

    refusal = ensure_sandbox(install)
    if refusal:
        print(refusal)
        return 3
    _, coursedir = nbgrader_api(root)
    ledger = Ledger(root, assignment, coursedir.db_url)
    ledger.sweep()
    ledger.restore_auto = False  # the automatic marks are the workers'; hand marks are the ledger's
    chunks = [todo[i::jobs] for i in range(jobs) if todo[i::jobs]]
    with tempfile.TemporaryDirectory(prefix="grade-jobs-") as tmp:
        outs = [Path(tmp) / f"worker{i}.json" for i in range(len(chunks))]
        procs = [subprocess.Popen([sys.executable, __file__, "--root", str(root), "autograde", assignment, *chunk,
                                   "--worker", str(out)], stdout=subprocess.PIPE, text=True)
                 for out, chunk in zip(outs, chunks)]
        done = 0
        sel = selectors.DefaultSelector()
        for p in procs:
            sel.register(p.stdout, selectors.EVENT_READ)
        while sel.get_map():
            for key, _ in sel.select():
                line = key.fileobj.readline()
                if not line:
                    sel.unregister(key.fileobj)
                    continue
                m = re.match(r"grade\.py: \[\d+/\d+\] (.*)", line)
                if m:
                    done += 1
                    print(f"grade.py: [{done}/{len(todo)}] {m.group(1)}", flush=True)
        rcs = [p.wait() for p in procs]
        for sid in todo:
            status.pop(sid, None)
        for out in outs:
            status.update(_load(out))
    missing = [sid for sid in todo if sid not in status]
    for sid in missing:
        status[sid] = {"status": "failed", "reason": "its grading worker stopped", "notes": [], "marks": {}}
    ledger.restore_gradebook()
    _save(status_path, status)
    n_failed = sum(status[sid].get("status") != "graded" for sid in todo)
    print(f"grade.py: {len(todo) - n_failed} graded, {n_failed} failed to grade ({len(chunks)} jobs)")
    return 0 if not any(rcs) else 1


# ------------------------------------------------------------------------------------------- export
def _label(grade_id: str) -> str:
    """q1_2 -> Q1(2)."""
    m = re.fullmatch(r"q(\d+)_(\d+)", grade_id)
    return f"Q{m.group(1)}({m.group(2)})" if m else grade_id


def class_table(root: Path, assignment: str) -> tuple[list, list[dict]]:
    """(parts, one dict per student) from the gradebook, the hand-mark ledger, the grading records and the
    collection manifest: what export and feedback both show, so that they agree."""
    from course_lib.checks_assignment2 import AUTO_PARTS
    from grading_marks import NEEDS_REVIEW, Ledger
    from nbgrader.api import Gradebook, MissingEntry

    course_env()
    _, coursedir = nbgrader_api(root)
    status = _load(_records(root, STATUS_NAME, assignment))
    manifest = _load(_records(root, MANIFEST_NAME, assignment))
    ledger = Ledger(root, assignment, coursedir.db_url)
    ledger.sweep()
    out = []
    with Gradebook(coursedir.db_url, coursedir.course_id) as gb:
        try:
            a = gb.find_assignment(assignment)
        except MissingEntry:
            raise SystemExit(f"grade.py: {assignment} is not in the gradebook: run `release {assignment}` first") from None
        cells = [(nb.name, c.name, _label(c.name), float(c.max_score)) for nb in a.notebooks for c in nb.grade_cells]
        max_total = sum(c[3] for c in cells)
        students = sorted({p.parent.name for p in (root / "submitted").glob(f"*/{assignment}") if p.is_dir()}
                          | set(status) | set(manifest))
        for sid in students:
            m, st = manifest.get(sid, {}), status.get(sid, {})
            row = dict(student_id=sid, name=m.get("name", sid), lms_name=m.get("lms_name", ""), parts={},
                       total=None, max=max_total, awaiting=[], overrides=[], review=False,
                       sandbox=st.get("sandbox", ""), notes=list(m.get("notes", [])) + list(st.get("notes", [])))
            if st.get("sandbox", "").startswith("not sandboxed"):
                row["notes"].append(st["sandbox"])
            reason = m.get("problem") if not m.get("notebook") else ""
            if not reason:
                reason = m.get("problem") or (st.get("reason") if st.get("status") == "failed" else "")
                reason = f"failed to grade: {reason}" if reason else ""
                if not reason and st.get("status") != "graded":
                    reason = "failed to grade: not autograded yet (run `grade.py autograde`)"
            if reason:
                row["status"] = reason
                out.append(row)
                continue
            total = 0.0
            for nb_name, gid, label, top in cells:
                try:
                    g = gb.find_grade(gid, nb_name, assignment, sid)
                except MissingEntry:
                    g = None
                hand = ledger.hand(sid, gid)
                auto = None if g is None else g.auto_score
                message = st.get("messages", {}).get(label, "")
                if hand is not None:
                    mark = float(hand["score"])
                    if auto is not None and label in AUTO_PARTS:
                        was = hand.get("auto_at_marking")
                        text = f"{label}: hand mark {mark:g} ({hand['origin']}, {hand['time']}), automatic {auto:g}"
                        if was is not None and float(was) != float(auto):
                            text += f" (it was {float(was):g} when marked by hand)"
                            row["review"] = True
                        row["overrides"].append(text)
                elif auto is not None:
                    mark = float(auto)
                else:
                    mark = None
                    row["awaiting"].append(label)
                row["parts"][label] = dict(mark=mark, max=top, message=message, hand=hand, auto=auto)
                total += mark or 0.0
            row["total"] = total
            row["status"] = (NEEDS_REVIEW if row["review"] else
                             "awaiting manual grading" if row["awaiting"] else "graded")
            out.append(row)
    return [(c[2], c[3]) for c in cells], out


def export(root: Path, assignment: str, csv_path: Path) -> int:
    """Write the CSV gradebook (UTF-8 with BOM): one row per download entry, marks, status, hand marks, sandbox."""
    parts, rows = class_table(root, assignment)
    header = (["student_id", "name", "lms_name", "status"] + [f"{p} [{top:g}]" for p, top in parts]
              + ["total", "max", "awaiting_manual_grading", "hand_marks", "sandbox", "notes"])
    with open(csv_path, "w", newline="", encoding="utf-8-sig") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            marks = [("" if r["parts"].get(p, {}).get("mark") is None else f"{r['parts'][p]['mark']:g}")
                     for p, _ in parts]
            w.writerow([r["student_id"], r["name"], r["lms_name"], r["status"], *marks,
                        "" if r["total"] is None else f"{r['total']:g}", f"{r['max']:g}", "; ".join(r["awaiting"]),
                        "; ".join(r["overrides"]), r["sandbox"], "; ".join(r["notes"])])
    n_bad = sum(not r["status"].startswith(("graded", "awaiting", "needs review")) for r in rows)
    print(f"grade.py: {len(rows)} row(s) written to {csv_path}"
          + (f"; {n_bad} with nothing graded (see the status column)" if n_bad else ""))
    return 0


def mark(root: Path, assignment: str, sid: str, part: str, score: float) -> int:
    """A hand mark given by command (recorded with its time and origin, as the formgrader's are)."""
    from grading_marks import Ledger

    _, coursedir = nbgrader_api(root)
    gid = re.sub(r"Q(\d+)\((\d+)\)", r"q\1_\2", part)
    Ledger(root, assignment, coursedir.db_url).record(sid, gid, score)
    print(f"grade.py: {sid} {part}: hand mark {score:g} recorded")
    return 0


# ------------------------------------------------------------------------------------------- feedback
def feedback(root: Path, assignment: str) -> int:
    """feedback/<student>/<assignment>/<assignment>.html from the grader's marks and reasons only."""
    from grading_feedback import write_feedback

    parts, rows = class_table(root, assignment)
    n = 0
    for r in rows:
        if r["total"] is None:
            continue
        write_feedback(root / "feedback" / r["student_id"] / assignment / f"{assignment}.html", assignment, parts, r)
        n += 1
    print(f"grade.py: feedback written for {n} student(s) in feedback/<student>/{assignment}/{assignment}.html")
    return 0


# ------------------------------------------------------------------------------------------- lab
def instructor_lab(root: Path, port: int | None, ip: str | None, no_browser: bool, args: list[str]) -> int:
    """JupyterLab with the nbgrader instructor tools (formgrader, create assignment, course list)."""
    course_env()
    cmd = [sys.executable, "-m", "jupyterlab", f"--ServerApp.root_dir={root}",
           *([f"--ServerApp.port={port}"] if port else []), *([f"--ServerApp.ip={ip}"] if ip else []),
           *(["--no-browser"] if no_browser else []), *args]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")
    print("grade.py: starting the instructor's JupyterLab (menu Nbgrader -> Formgrader):", " ".join(cmd[2:]),
          flush=True)
    return subprocess.call(cmd, cwd=root)


def _under_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="grade.py", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=ROOT, help="course directory (holds nbgrader_config.py)")
    ap.add_argument("--install-sandbox", action="store_true",
                    help="install bubblewrap with apt-get when it is missing (as under CI=true)")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("release", help="regenerate exercises/<assignment> from solutions/ (always --force)")
    s.add_argument("assignment")
    s = sub.add_parser("collect", help="take in a folder of submissions (an LMS download)")
    s.add_argument("assignment")
    s.add_argument("folder", type=Path)
    s = sub.add_parser("autograde", help="grade the submissions, each in a sandbox (or refuse)")
    s.add_argument("assignment")
    s.add_argument("students", nargs="*", help="only these student ids (default: all collected)")
    s.add_argument("--no-sandbox", action="store_true",
                   help="grade without bubblewrap anyway (every row and feedback file says 'not sandboxed')")
    s.add_argument("--jobs", type=int, default=1, help="grade in N processes, each submission in its own sandbox")
    s.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    s = sub.add_parser("export", help="write the CSV gradebook")
    s.add_argument("assignment")
    s.add_argument("csv", type=Path, nargs="?", default=Path("grades.csv"))
    s = sub.add_parser("feedback", help="one HTML page per student in feedback/, from the grader's marks")
    s.add_argument("assignment")
    s = sub.add_parser("mark", help="give a hand mark by command (recorded with time and origin)")
    s.add_argument("assignment")
    s.add_argument("student")
    s.add_argument("part", help='e.g. "Q1(3)"')
    s.add_argument("score", type=float)
    sub.add_parser("setup-sandbox", help="install bubblewrap with apt-get (Linux, as root)")
    s = sub.add_parser("lab", help="the instructor's JupyterLab with the formgrader")
    s.add_argument("--port", type=int)
    s.add_argument("--ip")
    s.add_argument("--no-browser", action="store_true")
    s.add_argument("lab_args", nargs=argparse.REMAINDER)
    args = ap.parse_args(argv)
    root = args.root.resolve()
    if not (root / "nbgrader_config.py").exists():
        raise SystemExit(f"grade.py: {root} has no nbgrader_config.py")
    if args.command == "release":
        return release(root, args.assignment)
    if args.command == "collect":
        return collect(root, args.assignment, args.folder)
    if args.command == "autograde":
        return autograde(root, args.assignment, args.students or None, sandbox=not args.no_sandbox,
                         install=args.install_sandbox or _under_ci(), jobs=max(1, args.jobs),
                         worker_out=args.worker)
    if args.command == "setup-sandbox":
        refusal = ensure_sandbox(install=True)
        print(refusal or "grade.py: the sandbox works (bubblewrap)")
        return 3 if refusal else 0
    if args.command == "lab":
        return instructor_lab(root, args.port, args.ip, args.no_browser, args.lab_args)
    if args.command == "feedback":
        return feedback(root, args.assignment)
    if args.command == "mark":
        return mark(root, args.assignment, args.student, args.part, args.score)
    return export(root, args.assignment, args.csv)


if __name__ == "__main__":
    sys.exit(main())
