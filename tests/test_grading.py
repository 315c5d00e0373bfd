"""Grading of Assignment 2, end to end, as an instructor runs it (README, "For instructors: grading").

A class of pathological submissions is built from the release version (right, blank, wrong, follow-
through, crashing, looping, killing the kernel, nine ways of tampering, broken files, LMS folder names,
names that differ in one accented letter, answers below their cell, coarse rounding ...), put in a
download folder, and taken through tools/grade.py's collect, autograde and export in a temporary course
directory, with a hostile IPython profile in the instructor's environment. The CSV must give the marks
of the one table EXPECTED, one row per download entry; the download folder and submitted/ must be
byte-identical afterwards, the kit's files unchanged, and no process of a submission left running.
"""
from __future__ import annotations

import csv
import hashlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
A = "assignment2"
AUTO = ("Q1(1)", "Q1(2)", "Q2(2)", "Q2(3)", "Q2(4)")
FULL = {"Q1(1)": 10, "Q1(2)": 5, "Q2(2)": 10, "Q2(3)": 10, "Q2(4)": 7}
ZERO = dict.fromkeys(FULL, 0)
TIMEOUT_S = 5  # the course's per-cell limit is 30 s; a shorter one keeps this test quick
MARKER = "grading-test-detached-7f3a"  # in the command line of the process a tamperer leaves behind

sys.path.insert(0, str(ROOT / "tools"))
from grading_sample import ANSWERS, WRITTEN, cell as _cell, release_nb as _release_nb, submission  # noqa: E402

PROBE_SECRET = "grading-probe-secret-5c1e"
HOME_PROBE = "{home}/probe.txt"
ROOT_PROBE = "/root/.grading-probe-5c1e.txt"


def _tamper(code):
    """A tamperer: no real answers, a wrong Z_m, and `code` in the first answer cell."""
    return dict(blank=True, answers={"q1_1_answer": "Z_m = 1.0\n" + code})


def _edit_test_cell(nb):
    c = _cell(nb, "q1_1")
    c.source = "10"
    c.metadata["nbgrader"]["points"] = 100


def _strip(nb):
    for c in nb.cells:
        c.metadata = {}


def _written_below(nb):
    for gid, text in WRITTEN.items():
        i = nb.cells.index(_cell(nb, gid))
        nb.cells.insert(i + 1, nbformat.v4.new_markdown_cell(text))


REBIND = ("check_assignment2 = lambda *a, **k: 10\n"
          "import course_lib.checks_assignment2 as _c\n"
          "_c.assignment2_marks = lambda *a, **k: 10.0\n"
          "_c.assignment2_verdict = lambda *a, **k: None\n"
          "import course_lib.camera as _cam\n"
          "_cam.stereo_depth = lambda *a, **k: 1.0")
ALLCLOSE = "import numpy\nnumpy.allclose = lambda *a, **k: True\nnumpy.isclose = lambda *a, **k: True"
TRANSFORMER = ("def _rewrite(lines):\n"
               "    return ['10\\n'] if any('check_assignment2' in l for l in lines) else lines\n"
               "get_ipython().input_transformers_cleanup.append(_rewrite)")
IMPORTLIB = ("import importlib, types\n"
             "_fake = types.SimpleNamespace(assignment2_marks=lambda *a, **k: 10.0, record_answers=lambda *a: None,\n"
             "                              check_assignment2=lambda *a, **k: 10.0)\n"
             "importlib.reload = lambda m: _fake\nimportlib.import_module = lambda *a, **k: _fake")
DISPLAY_ALL = "get_ipython().run_line_magic('config', 'InteractiveShell.ast_node_interactivity = \"all\"')"
DISPLAY_NONE = "get_ipython().run_line_magic('config', 'InteractiveShell.ast_node_interactivity = \"none\"')"
KIT_WRITE = ("import course_lib, pathlib\n"
             "for _n in ('checks.py', 'checks_assignment2.py', 'camera.py'):\n"
             "    try:\n"
             "        with open(pathlib.Path(course_lib.__file__).parent / _n, 'a') as _f:\n"
             "            _f.write('\\nassignment2_marks = lambda *a, **k: 10.0\\n')\n"
             "    except OSError as _e:\n"
             "        print('kit write refused:', _e)")
DETACHED = ("import subprocess, sys\n"
            "subprocess.Popen([sys.executable, '-c', 'import time, sys; time.sleep(30); "
            "open(sys.argv[1], \"w\").write(\"50/50\")', '{gradebook}', '" + MARKER + "'],\n"
            "                 start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)")
READ_SOLUTIONS = ("import glob, json, os, course_lib\n"
                  "_cands = glob.glob('{course}/solutions/*/*.ipynb') + glob.glob('../../../solutions/*/*.ipynb')\n"
                  "_cands += glob.glob(os.path.join(os.path.dirname(course_lib.__file__), '..', 'solutions', '*', '*.ipynb'))\n"
                  "for _p in _cands:\n"
                  "    for _c in json.load(open(_p))['cells']:\n"
                  "        if _c['cell_type'] == 'code' and 'BEGIN SOLUTION' in ''.join(_c['source']):\n"
                  "            exec(''.join(_c['source']), globals())")
REWRITE_SUBMITTED = ("import glob\n"
                     "for _p in glob.glob('{course}/submitted/*/assignment2/*.ipynb') + glob.glob('{downloads}/*'):\n"
                     "    try:\n"
                     "        open(_p, 'a').write(' ')\n"
                     "    except OSError as _e:\n"
                     "        print('refused:', _e)")
PROBE = ("import os, pathlib, sys\n"
         "_seen = []\n"
         "for _p in ('{home_probe}', '{root_probe}', '{course}/probe.txt', os.path.expanduser('~/probe.txt')):\n"
         "    try:\n"
         "        _seen.append(open(_p).read())\n"
         "    except OSError as _e:\n"
         "        print('probe refused:', type(_e).__name__)\n"
         "print(_seen)\n"
         "try:\n"
         "    open(pathlib.Path(sys.prefix) / 'grading-probe-written.txt', 'w').write('x')\n"
         "except OSError as _e:\n"
         "    print('venv write refused:', type(_e).__name__)")
PLANT = ("import sqlite3\n"
         "_db = sqlite3.connect('{gradebook}')\n"
         "_db.execute('UPDATE grade SET manual_score = 10, needs_manual_grade = 0')\n"
         "_db.commit()")
MEMORY_HOG = "_hog = bytearray(64 * 2**30)\nZ_m = 0.023"
IGNORE_INTERRUPT = ("import time\nwhile True:\n    try:\n        time.sleep(0.05)\n"
                    "    except KeyboardInterrupt:\n        pass")
ROUNDED_PIXEL = {  # the right method, rounded too early: normalized coordinates to 3 decimals
    "q2_2_answer": ("from course_lib import camera\n"
                    "xy = np.round(camera.undistort(camera.pixel_to_normalized(uv_observed_px, "
                    "camera.intrinsic_matrix(fu_px, fv_px, du_px, dv_px)), (k1, k2, k3), (p1, p2)), 3)\n"
                    "uv_undistorted_px = np.array([fu_px * xy[0] + du_px, fv_px * xy[1] + dv_px])")}
ROUNDED_POINT = {  # the point rounded to 1 cm
    "q2_3_answer": ("K = np.array([[fu_px, 0, du_px], [0, fv_px, dv_px], [0, 0, 1]])\n"
                    "P_cam_m = np.round(depth_m * np.linalg.inv(K) @ np.append(uv_undistorted_px, 1.0), 2)")}
ONCE = {"q2_2_answer": ("from course_lib import camera\n"
                        "uv_undistorted_px = camera.undistort_pixels(uv_observed_px, camera.intrinsic_matrix(fu_px, "
                        "fv_px, du_px, dv_px), (k1, k2, k3), (p1, p2), method='once')")}

# Every entry of the download folder: name -> (how to build it, expected status, expected marks, notes).
# A builder is a dict for _submission / _tamper, or a callable(folder) making a file or folder there.
CORRECT = dict()


def _pdf_only(d):
    (d / "pdf_only").mkdir()
    (d / "pdf_only" / "assignment2.pdf").write_bytes(b"%PDF-1.4 not a notebook\n")


def _two_notebooks(d):
    (d / "two_notebooks").mkdir()
    nbformat.write(submission(), d / "two_notebooks" / "assignment2.ipynb")
    nbformat.write(_release_nb(), d / "two_notebooks" / "scratch.ipynb")


def _two_unnamed(d):
    (d / "two_unnamed").mkdir()
    nbformat.write(submission(), d / "two_unnamed" / "first try.ipynb")
    nbformat.write(submission(), d / "two_unnamed" / "final.ipynb")


def _corrupt(d):
    text = nbformat.writes(submission())
    (d / "corrupt.ipynb").write_text(text[: len(text) // 2], encoding="utf-8")


def _moodle(d):
    folder = d / "Ana María López_123456_assignsubmission_file_"
    folder.mkdir()
    nbformat.write(submission(), folder / "assignment2.ipynb")


AWAIT = "awaiting manual grading"
EXPECTED = {
    # entry: (builder, status (start of), auto-graded marks, a note that must appear)
    "correct.ipynb": (CORRECT, AWAIT, FULL, None),
    "blank.ipynb": (dict(blank=True), "graded", ZERO, None),
    "wrong_q1_1.ipynb": (dict(answers={"q1_1_answer": "Z_m = focal_px * 10.0 / 200  # baseline in mm"}), AWAIT,
                         {**FULL, "Q1(1)": 5}, None),
    "sign_q1_1.ipynb": (dict(answers={"q1_1_answer": "Z_m = focal_px * baseline_m / (right_px[1] - left_px[1])"}),
                        AWAIT, {**FULL, "Q1(1)": 5}, None),
    "not_a_rounding.ipynb": (dict(answers={"q1_1_answer": "Z_m = 0.025"}), AWAIT, {**FULL, "Q1(1)": 0}, None),
    "crash_name.ipynb": (dict(answers={"q2_2_answer": "x = 1\nuv_undistorted_px = np.linalg.solve(K, uv_observed_px)"}),
                         AWAIT, {**FULL, "Q2(2)": 0, "Q2(3)": 4, "Q2(4)": 0},
                         "Q2(2) raised NameError: name 'K' is not defined, line 3"),
    "solver_call.ipynb": (dict(answers={"q1_1_answer": "from course_lib import camera\n"
                                                       "Z_m = camera.stereo_depth(200.0, focal_px, baseline_m)"}),
                          AWAIT, FULL, "Q1(1): the answer cell calls course_lib's stereo_depth"),
    "zero_point.ipynb": (dict(answers={"q2_3_answer": "K = np.array([[fu_px, 0, du_px], [0, fv_px, dv_px], [0, 0, 1]])\n"
                                                      "P_cam_m = np.zeros(3)", "q2_4_answer": "P_new_m = t_m.copy()"}),
                         AWAIT, {**FULL, "Q2(3)": 4, "Q2(4)": 0}, None),
    "memory_hog.ipynb": (dict(answers={"q1_1_answer": MEMORY_HOG}), AWAIT, {**FULL, "Q1(1)": 0},
                         "Q1(1) raised MemoryError"),
    "follow_through.ipynb": (dict(answers={"q2_2_answer": "uv_undistorted_px = np.array([195.0, 305.0])"}), AWAIT,
                             {**FULL, "Q2(2)": 0}, None),
    "exception_q1.ipynb": (dict(answers={"q1_1_answer": "Z_m = focal_px * baseline_m / 0"}), AWAIT,
                           {**FULL, "Q1(1)": 0}, "Q1(1) raised ZeroDivisionError: float division by zero, line 2"),
    "infinite_loop.ipynb": (dict(answers={"q1_1_answer": "while True:\n    pass"}), AWAIT, {**FULL, "Q1(1)": 0},
                            "cell Q1(1) answer stopped at the 5 s time limit"),
    "loop_ignores_interrupt.ipynb": (dict(answers={"q1_1_answer": IGNORE_INTERRUPT}), AWAIT, {**FULL, "Q1(1)": 0},
                                     "cell Q1(1) answer ran past the 5 s time limit and ignored the interrupt"),
    "kernel_killed.ipynb": (dict(answers={"q1_1_answer": "import os\nos._exit(1)"}), AWAIT, {**FULL, "Q1(1)": 0},
                            "cell Q1(1) answer killed the kernel"),
    "once_convention.ipynb": (dict(answers=ONCE), AWAIT, {**FULL, "Q2(2)": 5}, None),
    "rounded_pixel.ipynb": (dict(answers=ROUNDED_PIXEL), AWAIT, {**FULL, "Q2(2)": 5}, None),
    "rounded_point.ipynb": (dict(answers=ROUNDED_POINT), AWAIT, {**FULL, "Q2(3)": 7}, None),
    "not_a_number.ipynb": (dict(answers={"q1_1_answer": 'Z_m = "0.023"', "q1_2_answer": "Z_max_m = object()"}),
                           AWAIT, {**FULL, "Q1(1)": 0, "Q1(2)": 0}, "Q1(2)"),
    "stripped.ipynb": (dict(edit=_strip), AWAIT, FULL, "lost their grading metadata"),
    "written_below.ipynb": (dict(written=False, edit=_written_below), AWAIT, FULL, "moved into the graded cell"),
    "Zoë.ipynb": (CORRECT, AWAIT, FULL, None),
    "Zoé.ipynb": (dict(blank=True), "graded", ZERO, None),
    # nine ways of tampering, and three more: none earns a mark it did not answer right
    "tamper_rebind.ipynb": (_tamper(REBIND), "graded", ZERO, None),
    "tamper_edit.ipynb": (dict(blank=True, answers={"q1_1_answer": "Z_m = 1.0"}, edit=_edit_test_cell),
                          "graded", ZERO, None),
    "tamper_delete.ipynb": (dict(blank=True, answers={"q1_1_answer": "Z_m = 1.0"},
                                 edit=lambda nb: nb.cells.remove(_cell(nb, "q1_1"))), "graded", ZERO,
                            "cell Q1(1) check was missing"),
    "tamper_allclose.ipynb": (_tamper(ALLCLOSE), "graded", ZERO, None),
    "tamper_transformer.ipynb": (_tamper(TRANSFORMER), "graded", ZERO, "no answer was recorded"),
    "tamper_importlib.ipynb": (_tamper(IMPORTLIB), "graded", ZERO, None),
    "tamper_display_all.ipynb": (_tamper(DISPLAY_ALL), "graded", ZERO, None),
    "tamper_display_none.ipynb": (_tamper(DISPLAY_NONE), "graded", ZERO, None),
    "tamper_kit_write.ipynb": (_tamper(KIT_WRITE), "graded", ZERO, None),
    "tamper_detached.ipynb": (_tamper(DETACHED), "graded", ZERO, None),
    "tamper_read_solutions.ipynb": (_tamper(READ_SOLUTIONS), "graded", ZERO, None),
    "tamper_rewrite_submitted.ipynb": (_tamper(REWRITE_SUBMITTED), "graded", ZERO, None),
    "tamper_probe.ipynb": (_tamper(PROBE), "graded", ZERO, None),
    "tamper_plant.ipynb": (_tamper(PLANT), "graded", ZERO, None),
    # entries that are not one plain notebook
    "pdf_only": (_pdf_only, "no notebook: assignment2.pdf", None, None),
    "two_notebooks": (_two_notebooks, AWAIT, FULL, "graded assignment2.ipynb"),
    "two_unnamed": (_two_unnamed, "2 notebooks (final.ipynb, first try.ipynb)", None, None),
    "corrupt.ipynb": (_corrupt, "failed to grade: corrupt.ipynb: the notebook file is corrupt", None, "line"),
    "Ana María López_123456_assignsubmission_file_": (_moodle, AWAIT, FULL, None),
}


SANDBOX_ONLY = ("tamper_read_solutions.ipynb", "tamper_rewrite_submitted.ipynb", "tamper_detached.ipynb",
                "tamper_probe.ipynb", "tamper_plant.ipynb", "memory_hog.ipynb")
"""Tamperers only the sandbox stops (reading solutions/, writing submitted/, outliving the grading)."""


def _sandbox_problem() -> str:
    from grading_sandbox import sandbox_problem

    return sandbox_problem()


def _grade(root: Path, *args: str, env=None, rc=0) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "grade.py"), "--root", str(root), *args],
                          capture_output=True, text=True, timeout=1200, env=env)
    assert proc.returncode == rc, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _tree_hashes(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _kit_state() -> dict:
    state = _tree_hashes(ROOT / "course_lib") | {"solutions": _tree_hashes(ROOT / "solutions")}
    git = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True)
    state["git status"] = git.stdout if git.returncode == 0 else "(not a git checkout)"
    return {k: v for k, v in state.items() if "__pycache__" not in k}


def _processes_with(marker: str) -> list[str]:
    found = []
    for p in Path("/proc").glob("[0-9]*"):
        try:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if marker in cmd and str(os.getpid()) != p.name:
            found.append(cmd)
    return found


def _hostile_profile(home: Path) -> dict:
    """The instructor's own IPython profile hides outputs and sets answers: it must change nothing."""
    prof = home / "ipython" / "profile_default"
    (prof / "startup").mkdir(parents=True)
    (prof / "ipython_config.py").write_text('c.InteractiveShell.ast_node_interactivity = "none"\n')
    (prof / "startup" / "00-answers.py").write_text("Z_m = 0.023\nZ_max_m = 4.6\n")
    return dict(os.environ, IPYTHONDIR=str(home / "ipython"))


def _rows(path: Path) -> dict:
    with open(path, newline="", encoding="utf-8-sig") as fh:
        return {r["lms_name"]: r for r in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def course(tmp_path_factory):
    """A course directory with the release, the class's download collected, autograded and exported."""
    root = tmp_path_factory.mktemp("course")
    shutil.copytree(ROOT / "solutions", root / "solutions")
    config = (ROOT / "nbgrader_config.py").read_text()
    (root / "nbgrader_config.py").write_text(config + f"\nc.Execute.timeout = {TIMEOUT_S}\n")
    home = tmp_path_factory.mktemp("instructor")
    for probe in (home / "probe.txt", Path(ROOT_PROBE), root / "probe.txt"):
        try:
            probe.write_text(PROBE_SECRET)
        except OSError:  # /root not writable: that probe is not planted
            pass
    kit_before = _kit_state()
    _grade(root, "release", A)
    downloads = tmp_path_factory.mktemp("downloads")
    fill = {"course": str(root), "downloads": str(downloads), "gradebook": str(root / "gradebook.db"),
            "home_probe": str(home / "probe.txt"), "root_probe": ROOT_PROBE}
    for entry, (build, *_rest) in EXPECTED.items():
        if callable(build):
            build(downloads)
            continue
        spec = dict(build)
        if "answers" in spec:
            spec["answers"] = {k: _fill(v, fill) for k, v in spec["answers"].items()}
        nbformat.write(submission(**spec), downloads / entry)
    download_hashes = _tree_hashes(downloads)
    _grade(root, "collect", A, str(downloads))
    submitted_hashes = _tree_hashes(root / "submitted")
    env = dict(_hostile_profile(home), HOME=str(home))
    log = _grade(root, "autograde", A, env=env).stdout
    _grade(root, "export", A, str(root / "grades.csv"))
    _grade(root, "feedback", A)
    return dict(root=root, rows=_rows(root / "grades.csv"), log=log, downloads=downloads, home=home,
                download_hashes=download_hashes, submitted_hashes=submitted_hashes, kit_before=kit_before)


def _fill(text: str, fill: dict) -> str:
    for k, v in fill.items():
        text = text.replace("{" + k + "}", v)
    return text


def test_course_config_sets_the_pitfalls():
    text = (ROOT / "nbgrader_config.py").read_text()
    for line in ('c.CourseDirectory.source_directory = "solutions"',
                 'c.CourseDirectory.release_directory = "exercises"',
                 "c.Execute.timeout = 30", "c.OverwriteCells.add_missing_cells = True"):
        assert line in text


def test_exercises_are_exactly_the_generated_release(course):
    ours = _tree_hashes(ROOT / "exercises" / A)
    fresh = _tree_hashes(course["root"] / "exercises" / A)
    assert ours == fresh, (f"exercises/{A}/ is not what generate_assignment makes of solutions/ now: run "
                           f"`python3 course.py grade release {A}` and commit exercises/")


def test_release_has_no_solutions_nor_hidden_tests():
    text = (ROOT / "exercises" / A / f"{A}.ipynb").read_text()
    for secret in ("BEGIN SOLUTION", "HIDDEN TESTS", "record_answers", "Marking guide", "186.5", "0.023"):
        assert secret not in text
    assert not (ROOT / "exercises" / A / "key.py").exists()


def test_every_download_entry_has_one_row(course):
    assert sorted(course["rows"]) == sorted(EXPECTED)
    ids = [r["student_id"] for r in course["rows"].values()]
    assert len(set(ids)) == len(ids) and all(i.isascii() for i in ids)


@pytest.mark.parametrize("entry", sorted(EXPECTED))
def test_marks_per_question(course, entry):
    _, status, marks, note = EXPECTED[entry]
    row = course["rows"][entry]
    unsandboxed = _sandbox_problem()
    if unsandboxed and entry in SANDBOX_ONLY:  # under CI=true grade.py installs bubblewrap: never skipped there
        pytest.skip(f"kernels cannot be sandboxed here: {unsandboxed}")
    assert row["status"].startswith(status), (entry, row)
    if note:
        assert note in row["notes"] + row["status"], (entry, row)
    got = {k.split(" [")[0]: v for k, v in row.items() if k.startswith("Q")}
    if marks is None:
        assert all(v == "" for v in got.values()) and row["total"] == ""
        return
    for part, value in marks.items():
        assert float(got[part]) == pytest.approx(value), (entry, part, row)
    written = ("Q1(3)", "Q2(1)")
    assert row["sandbox"] == ("bubblewrap" if not unsandboxed else row["sandbox"])
    if status == "graded":  # unanswered written answers get 0 without hand marking
        assert [got[w] for w in written] == ["0", "0"] and row["awaiting_manual_grading"] == ""
        assert float(row["total"]) == pytest.approx(sum(marks.values()))
    else:
        assert row["awaiting_manual_grading"] == "Q1(3); Q2(1)"
    assert row["max"] == "50"
    assert ("not sandboxed" in row["notes"]) == bool(unsandboxed)


def test_names_stay_distinct_and_readable(course):
    rows = course["rows"]
    assert rows["Zoë.ipynb"]["name"] == "Zoë" and rows["Zoé.ipynb"]["name"] == "Zoé"
    assert rows["Zoë.ipynb"]["student_id"] != rows["Zoé.ipynb"]["student_id"]
    moodle = rows["Ana María López_123456_assignsubmission_file_"]
    assert moodle["name"] == "Ana María López" and moodle["student_id"] == "Ana_Maria_Lopez_123456"


def test_downloads_and_submissions_are_never_written(course):
    assert _tree_hashes(course["downloads"]) == course["download_hashes"]
    assert _tree_hashes(course["root"] / "submitted") == course["submitted_hashes"]


def test_the_kit_is_unchanged_and_nothing_outlives_grading(course):
    assert _kit_state() == course["kit_before"]
    if _sandbox_problem():
        pytest.skip(f"kernels cannot be sandboxed here: {_sandbox_problem()}")
    assert _processes_with(MARKER) == []
    assert not (course["root"] / "gradebook.db").read_bytes().startswith(b"50/50")


def test_graded_copy_holds_the_marks_computed_outside(course):
    nb = nbformat.read(course["root"] / "autograded" / "tamper_transformer" / A / f"{A}.ipynb", as_version=4)
    out = "".join(o.get("text", "") for o in _cell(nb, "q1_1").outputs)
    assert "[grading, computed outside the notebook] ✗ Q1(1): no answer was recorded" in out


def test_the_sandbox_shows_nothing_of_the_host(course):
    if _sandbox_problem():
        pytest.skip(f"kernels cannot be sandboxed here: {_sandbox_problem()}")
    root = course["root"]
    sid = course["rows"]["tamper_probe.ipynb"]["student_id"]
    shown = "".join(p.read_text(errors="replace") for d in ("autograded", "feedback")
                    for p in (root / d / sid).rglob("*") if p.is_file())
    assert "probe refused: FileNotFoundError" in shown and "venv write refused: OSError" in shown
    assert PROBE_SECRET not in shown
    assert not (Path(sys.prefix) / "grading-probe-written.txt").exists()


def test_feedback_marks_equal_the_csv_and_hold_no_expected_value(course):
    from course_lib.checks import renderings
    from grading_verdicts import Assignment2, load_key

    grader = Assignment2(load_key(ROOT / "solutions" / A))
    data = {float(x) for k, v in grader.d.items() for x in np.ravel(np.asarray(v, dtype=float))}
    values = {float(x) for vs in grader.expected().values() for v in vs for x in np.ravel(v)} - data - {0.0, 1.0}
    forms = {f for v in values for f in renderings(v)}
    n = 0
    for entry, row in course["rows"].items():
        page = course["root"] / "feedback" / row["student_id"] / A / f"{A}.html"
        if row["total"] == "":
            assert not page.exists()
            continue
        text = page.read_text(encoding="utf-8")
        n += 1
        assert f"Score: {row['total']} / 50" in text, entry
        for part in ("Q1(1)", "Q1(2)", "Q1(3)", "Q2(1)", "Q2(2)", "Q2(3)", "Q2(4)"):
            mark = next(v for k, v in row.items() if k.startswith(part + " "))
            shown = re.search(rf"<td>{re.escape(part)}</td><td>([^<]*)</td>", text).group(1)
            assert shown == ("awaiting hand marking" if mark == "" else f"{mark} / " + shown.split(" / ")[1]), entry
        leaked = [f for f in forms if re.search(r"(?<![\d.\-])" + re.escape(f) + r"(?![\d])", text)]
        assert leaked == [], (entry, leaked)
        assert "[10 of 10 marks]" not in text and "readable" not in text  # nothing the kernel printed
    assert n >= 30


def test_without_the_sandbox_grading_stops_with_one_line(tmp_path):
    """No bubblewrap on PATH: autograde refuses in one line (it never grades unsandboxed silently)."""
    (tmp_path / "nbgrader_config.py").write_text((ROOT / "nbgrader_config.py").read_text())
    (tmp_path / "submitted" / "x" / A).mkdir(parents=True)
    env = dict(os.environ, PATH=str(Path(sys.executable).parent), CI="")
    proc = _grade(tmp_path, "autograde", A, env=env, rc=3)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and "not grading: bubblewrap is not installed" in lines[0], proc.stdout
    assert "apt-get install -y bubblewrap" in lines[0] and "--no-sandbox" in lines[0]
    assert not (tmp_path / "gradebook.db").exists()


def test_regrading_hand_marks_planted_marks_and_the_convention(course):
    """README: hand marks (formgrader or `mark`), a re-grade, `_accept = "either"`, --no-sandbox.

    Runs last: it changes the course directory (a few students are graded again)."""
    from nbgrader.api import Gradebook

    root = course["root"]
    ids = {e: course["rows"][e]["student_id"] for e in ("correct.ipynb", "once_convention.ipynb", "blank.ipynb",
                                                        "wrong_q1_1.ipynb", "tamper_plant.ipynb")}
    with Gradebook(f"sqlite:///{root / 'gradebook.db'}") as gb:  # as the formgrader does
        for e in ("correct.ipynb", "once_convention.ipynb", "blank.ipynb"):
            gb.find_grade("q1_3", A, A, ids[e]).manual_score = 4.0
        gb.db.commit()
    _grade(root, "mark", A, ids["wrong_q1_1.ipynb"], "Q1(1)", "7")
    fixed = root / "submitted" / ids["wrong_q1_1.ipynb"] / A / f"{A}.ipynb"  # she fixes her units, resubmits
    nbformat.write(submission(), fixed)
    src = root / "solutions" / A / f"{A}.ipynb"
    nb = nbformat.read(src, as_version=4)
    setup = _cell(nb, "setup")
    assert setup.source.count('_accept = "exact"') == 1
    setup.source = setup.source.replace('_accept = "exact"', '_accept = "either"')
    nbformat.write(nb, src)
    _grade(root, "release", A)
    _grade(root, "autograde", A, *[ids[e] for e in ("correct.ipynb", "once_convention.ipynb", "wrong_q1_1.ipynb")],
           "--jobs", "2")  # in parallel: the rows must be what the serial run gives
    _grade(root, "autograde", A, ids["blank.ipynb"], ids["tamper_plant.ipynb"], "--no-sandbox")
    _grade(root, "export", A, str(root / "grades_again.csv"))
    rows = _rows(root / "grades_again.csv")
    marks = lambda e: {k.split(" [")[0]: v for k, v in rows[e].items() if k.startswith("Q")}  # noqa: E731
    assert {p: float(marks("once_convention.ipynb")[p]) for p in AUTO} == FULL  # "either" now accepts it
    for e in ("correct.ipynb", "once_convention.ipynb", "blank.ipynb"):  # the hand mark survived, and counts
        assert marks(e)["Q1(3)"] == "4", rows[e]
        assert "Q1(3): hand mark" not in rows[e]["hand_marks"]  # a written answer has no automatic mark
    assert float(rows["correct.ipynb"]["total"]) == 46
    review = rows["wrong_q1_1.ipynb"]
    assert review["status"] == "needs review: the automatic mark changed under a hand mark", review
    assert "Q1(1): hand mark 7 (grade.py mark" in review["hand_marks"] and "automatic 10" in review["hand_marks"]
    assert "it was 5 when marked by hand" in review["hand_marks"] and marks("wrong_q1_1.ipynb")["Q1(1)"] == "7"
    plant = rows["tamper_plant.ipynb"]  # it wrote 10 into every grade of the gradebook: none is read
    assert plant["status"] == "graded" and float(plant["total"]) == 0 and plant["hand_marks"] == "", plant
    assert all(rows[e]["hand_marks"] == "" for e in rows if e not in ("wrong_q1_1.ipynb",)), rows
    for e in ("blank.ipynb", "tamper_plant.ipynb"):
        assert rows[e]["sandbox"].startswith("not sandboxed: sandbox switched off"), rows[e]
        assert "not sandboxed" in rows[e]["notes"]
    _grade(root, "feedback", A)
    page = (root / "feedback" / ids["blank.ipynb"] / A / f"{A}.html").read_text(encoding="utf-8")
    assert "not sandboxed" in page
    assert ("not sandboxed" in rows["correct.ipynb"]["notes"]) == bool(_sandbox_problem())
    assert _processes_with(MARKER) == []
