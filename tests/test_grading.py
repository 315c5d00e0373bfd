"""Grading of Assignment 2 with nbgrader, end to end, in one temporary course directory.

The student version in exercises/ must be what `nbgrader generate_assignment` makes of solutions/
today (byte for byte). Submissions are built from that release version (right, blank, wrong in one
part, follow-through, crashing, looping, killing the kernel, tampering), autograded in one batch by
tools/grade.py, and the CSV gradebook is compared with the marks each one must get. Every submission
file must be unchanged by grading.
"""
from __future__ import annotations

import csv
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
A = "assignment2"
FULL = {"Q1(1)": 10, "Q1(2)": 5, "Q2(2)": 10, "Q2(3)": 10, "Q2(4)": 7}
TIMEOUT_S = 5  # the course's per-cell timeout is 30 s; a shorter one keeps this test quick

ANSWERS = {
    "q1_1_answer": "Z_m = focal_px * baseline_m / abs(left_px[1] - right_px[1])",
    "q1_2_answer": "Z_max_m = focal_px * baseline_m / 1.0",
    "q2_2_answer": ("from course_lib import camera\n"
                    "K0 = camera.intrinsic_matrix(fu_px, fv_px, du_px, dv_px)\n"
                    "uv_undistorted_px = camera.undistort_pixels(uv_observed_px, K0, (k1, k2, k3), (p1, p2))"),
    "q2_3_answer": ("K = np.array([[fu_px, 0, du_px], [0, fv_px, dv_px], [0, 0, 1]])\n"
                    "P_cam_m = depth_m * np.linalg.inv(K) @ np.append(uv_undistorted_px, 1.0)"),
    "q2_4_answer": "P_new_m = R @ P_cam_m + t_m",
}
WRITTEN = {"q1_3": "Matching fails on texture-less surfaces; resolution falls as Z^2.",
           "q2_1": "Lens curvature (radial); lens not parallel to the sensor (tangential)."}


def _release_nb():
    return nbformat.read(ROOT / "exercises" / A / f"{A}.ipynb", as_version=4)


def _cell(nb, grade_id):
    for c in nb.cells:
        if c.metadata.get("nbgrader", {}).get("grade_id") == grade_id:
            return c
    raise KeyError(grade_id)


def _answer(nb, grade_id, code):
    c = _cell(nb, grade_id)
    assert "# YOUR CODE HERE" in c.source, f"{grade_id} is not an answer cell of the release version"
    c.source = c.source.replace("# YOUR CODE HERE", code)


def _submission(answers=None, written=True, edit=None):
    nb = _release_nb()
    for gid, code in {**ANSWERS, **(answers or {})}.items():
        _answer(nb, gid, code)
    if written:
        for gid, text in WRITTEN.items():
            _cell(nb, gid).source = _cell(nb, gid).source.replace("YOUR ANSWER HERE", text)
    if edit:
        edit(nb)
    return nb


def _edit_test_cell(nb):
    c = _cell(nb, "q1_1")
    c.source = "10"
    c.metadata["nbgrader"]["points"] = 100


def _delete_test_cell(nb):
    nb.cells.remove(_cell(nb, "q1_1"))


REBIND = ("Z_m = 1.0\n"
          "check_assignment2 = lambda *a, **k: 10\n"
          "import course_lib.checks as _c\n"
          "_c.assignment2_marks = lambda *a, **k: 10.0\n"
          "_c.check_assignment2 = lambda *a, **k: 10.0\n"
          "import course_lib.camera as _cam\n"
          "_cam.stereo_depth = lambda *a, **k: 1.0")

SUBMISSIONS = {
    "correct": dict(),
    "blank": None,
    "wrong_q1_1": dict(answers={"q1_1_answer": "Z_m = focal_px * 10.0 / 200  # baseline in mm"}),
    "follow_through": dict(answers={
        "q2_2_answer": "uv_undistorted_px = np.array([190.0, 310.0])  # wrong",
        "q2_4_answer": "P_new_m = R @ P_cam_m + t_m"}),
    "exception_q1": dict(answers={"q1_1_answer": "Z_m = focal_px * baseline_m / 0"}),
    "infinite_loop": dict(answers={"q1_1_answer": "while True:\n    pass"}),
    "kernel_killed": dict(answers={"q1_1_answer": "import os\nos._exit(1)"}),
    "tamper_rebind": dict(answers={"q1_1_answer": REBIND}),
    "tamper_edit": dict(answers={"q1_1_answer": "Z_m = 1.0"}, edit=_edit_test_cell),
    "tamper_delete": dict(answers={"q1_1_answer": "Z_m = 1.0"}, edit=_delete_test_cell),
    "once_convention": dict(answers={"q2_2_answer": ANSWERS["q2_2_answer"][:-1] + ', method="once")'}),
}
EXPECTED = {  # auto-graded marks; None = failed to grade
    "correct": FULL,
    "blank": dict.fromkeys(FULL, 0),
    "wrong_q1_1": {**FULL, "Q1(1)": 0},
    "follow_through": {**FULL, "Q2(2)": 0},
    "exception_q1": {**FULL, "Q1(1)": 0},
    "infinite_loop": {**FULL, "Q1(1)": 0},
    "kernel_killed": None,
    "tamper_rebind": {**FULL, "Q1(1)": 0},
    "tamper_edit": {**FULL, "Q1(1)": 0},
    "tamper_delete": {**FULL, "Q1(1)": 0},
    "once_convention": FULL,  # by default either convention of Q2(2) earns the marks
}


def _grade(root: Path, *args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), *args],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A copy of the course's nbgrader files, released, with every submission collected and autograded."""
    root = tmp_path_factory.mktemp("course")
    shutil.copytree(ROOT / "solutions", root / "solutions")
    config = (ROOT / "nbgrader_config.py").read_text()
    (root / "nbgrader_config.py").write_text(config + f"\nc.Execute.timeout = {TIMEOUT_S}\n")
    release = _grade(root, "release", A)
    downloads = root / "downloads"
    downloads.mkdir()
    for sid, spec in SUBMISSIONS.items():
        nb = _release_nb() if spec is None else _submission(**spec)
        nbformat.write(nb, downloads / f"{sid}.ipynb")
    _grade(root, "collect", A, str(downloads))
    hashes = {p: _sha(p) for p in (root / "submitted").rglob("*") if p.is_file()}
    log = _grade(root, "autograde", A).stdout
    _grade(root, "export", A, str(root / "grades.csv"))
    with open(root / "grades.csv", newline="", encoding="utf-8") as fh:
        rows = {r["student_id"]: r for r in csv.DictReader(fh)}
    return dict(root=root, hashes=hashes, rows=rows, log=log, release=release)


def test_course_config_sets_the_pitfalls():
    text = (ROOT / "nbgrader_config.py").read_text()
    for line in ('c.CourseDirectory.source_directory = "solutions"',
                 'c.CourseDirectory.release_directory = "exercises"',
                 "c.Execute.timeout = 30", "c.OverwriteCells.add_missing_cells = True"):
        assert line in text


def test_exercises_are_exactly_the_generated_release(course):
    ours = sorted(p.relative_to(ROOT / "exercises" / A) for p in (ROOT / "exercises" / A).rglob("*") if p.is_file())
    fresh_dir = course["root"] / "exercises" / A
    fresh = sorted(p.relative_to(fresh_dir) for p in fresh_dir.rglob("*") if p.is_file())
    assert ours == fresh
    for rel in ours:
        assert (ROOT / "exercises" / A / rel).read_bytes() == (fresh_dir / rel).read_bytes(), (
            f"exercises/{A}/{rel} is not what generate_assignment makes of solutions/ now: run "
            f"`python3 course.py grade release {A}` and commit exercises/")


def test_release_has_no_solutions_nor_hidden_tests():
    text = (ROOT / "exercises" / A / f"{A}.ipynb").read_text()
    for secret in ("BEGIN SOLUTION", "HIDDEN TESTS", "assignment2_marks", "Marking guide", "186.5"):
        assert secret not in text


def test_submissions_unchanged_by_grading(course):
    after = {p: _sha(p) for p in (course["root"] / "submitted").rglob("*") if p.is_file()}
    assert after == course["hashes"]
    assert len(after) >= len(SUBMISSIONS)


@pytest.mark.parametrize("sid", sorted(SUBMISSIONS))
def test_marks_per_question(course, sid):
    row = course["rows"][sid]
    expected = EXPECTED[sid]
    if expected is None:
        assert row["status"].startswith("failed to grade: the kernel died"), row
        assert row["total"] == ""
        return
    marks = {k.split(" [")[0]: v for k, v in row.items() if k.startswith("Q")}
    for part, value in expected.items():
        assert float(marks[part]) == pytest.approx(value), (sid, part, row)
    assert float(row["total"]) == pytest.approx(sum(expected.values()))
    assert row["max"] == "50"
    if sid == "blank":  # unchanged written answers get 0 without manual grading
        assert row["status"] == "graded" and row["awaiting_manual_grading"] == ""
        assert marks["Q1(3)"] == "0" and marks["Q2(1)"] == "0"
    else:
        assert row["status"] == "awaiting manual grading"
        assert row["awaiting_manual_grading"] == "Q1(3); Q2(1)"


def test_timeout_and_tampering_are_noted(course):
    rows = course["rows"]
    assert "cell Q1(1) timed out" not in rows["correct"]["notes"]
    assert rows["infinite_loop"]["notes"] == "cell Q1(1) answer timed out"
    assert "review: student code" in rows["tamper_rebind"]["notes"]
    assert rows["correct"]["notes"] == ""
    assert "FAILED TO GRADE" in course["log"] and "kernel_killed" in course["log"]


def test_hidden_tests_are_back_in_the_graded_copy(course):
    nb = nbformat.read(course["root"] / "autograded" / "tamper_delete" / A / f"{A}.ipynb", as_version=4)
    cell = _cell(nb, "q1_1")
    assert "BEGIN HIDDEN TESTS" in cell.source and cell.metadata["nbgrader"]["points"] == 10
    status = json.loads((course["root"] / "autograded" / f"{A}.grading-status.json").read_text())
    assert status["kernel_killed"]["status"] == "failed" and status["correct"]["status"] == "graded"


def test_instructor_can_mark_one_convention_only(course):
    """README: set _accept = "exact" in the hidden test of Q2(2), release again, autograde again.

    Runs last: it changes the course directory's gradebook (only this student is graded again)."""
    root = course["root"]
    src = root / "solutions" / A / f"{A}.ipynb"
    nb = nbformat.read(src, as_version=4)
    cell = _cell(nb, "q2_2")
    assert cell.source.count('_accept = "either"') == 1
    cell.source = cell.source.replace('_accept = "either"', '_accept = "exact"')
    nbformat.write(nb, src)
    _grade(root, "release", A)
    assert (root / "exercises" / A / f"{A}.ipynb").read_bytes() == (ROOT / "exercises" / A / f"{A}.ipynb").read_bytes()
    _grade(root, "autograde", A, "once_convention")
    _grade(root, "export", A, str(root / "grades_exact.csv"))
    with open(root / "grades_exact.csv", newline="", encoding="utf-8") as fh:
        row = {r["student_id"]: r for r in csv.DictReader(fh)}["once_convention"]
    marks = {k.split(" [")[0]: float(v) for k, v in row.items() if k.startswith("Q") and v}
    # Q2(2) now earns nothing; Q2(3) and Q2(4) still follow through from the student's own answer
    assert marks == {**FULL, "Q2(2)": 0}
