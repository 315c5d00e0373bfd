"""The student edition (`python3 course.py edition DIR`, tools/edition.py) holds no answer.

The edition is built into a temporary folder (and its zip); every file in it, the zip's members
too, is scanned for every expected value of Assignment 2, taken from the instructor-side key
wherever it lives, in any copyable form (1-6 decimals, significant digits, scientific notation,
inside lists or matrices: :func:`course_lib.checks.find_values`), and for the source text of the
practice exercises' model solutions. Nothing may be found. A student lab started on the edition
serves nothing of solutions/. The build is deterministic, the student commands are two, and the
student test suite passes in the edition."""
from __future__ import annotations

import ast
import re
import json
import os
import secrets
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

import nbformat
import numpy as np
import pytest

from course_lib import camera, checks

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import edition  # noqa: E402

def assignment2_key() -> tuple[list[float], list[np.ndarray], list[str]]:
    """(every expected number, the matrices, where they came from) of Assignment 2's auto-graded parts,
    from the instructor-side key (solutions/assignment2/key.py) through the grader's own verdicts
    (tools/grading_verdicts.py): Q1(1) Z and Q1(2) Z_max first, then both accepted Q2(2) pixels, K,
    the Q2(3) points and the Q2(4) transformed points."""
    import grading_verdicts

    key_dir = ROOT / "solutions" / "assignment2"
    expected = grading_verdicts.Assignment2(grading_verdicts.load_key(key_dir)).expected()
    order = ("Q1(1)", "Q1(2)", "Q2(2)", "Q2(3)", "Q2(4)")
    assert sorted(expected) == sorted(order), f"the key's parts changed: {sorted(expected)}"
    K = np.asarray(expected["Q2(3)"][0], dtype=float)   # built from the given focal lengths: a matrix to look for
    pixels = [np.asarray(uv, dtype=float) for uv in expected["Q2(2)"]]
    normalized = [camera.pixel_to_normalized(uv, K) for uv in pixels]   # the Q2(2) working points
    points = [np.asarray(P, dtype=float) for P in expected["Q2(3)"][1:]]
    moved = [np.asarray(P, dtype=float) for P in expected["Q2(4)"]]
    values = [float(v) for v in (*expected["Q1(1)"], *expected["Q1(2)"])]
    values += [float(v) for a in (*pixels, *normalized, *points, *moved) for v in np.ravel(a)
               if float(v) != round(float(v))]   # a whole number (Z = the given depth) is data, not key
    matrices = [K, *pixels, *points, *moved]
    return values, matrices, [f"{key_dir.relative_to(ROOT)}/key.py via tools/grading_verdicts.py"]


def solution_cells() -> list[tuple[str, list[str]]]:
    """(notebook, lines) of every model-solution cell: the lines that appear in no other cell of the
    lecture notebooks (the model answer, not the set-up repeated from the exercise), of 12 characters
    or more, comments left out."""
    cells, others = [], []
    for path in edition.lecture_notebooks():
        for cell in nbformat.read(path, as_version=4).cells:
            lines = [" ".join(ln.split()) for ln in cell.source.splitlines()]
            if edition.is_solution(cell):
                cells.append((path.name, lines))
            else:
                others += lines
    other_text = "\n".join(others)
    return [(nb, [ln for ln in lines if len(ln) >= 12 and ln not in other_text and not ln.startswith("#")])
            for nb, lines in cells]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    target = tmp_path_factory.mktemp("edition") / "course-student"
    files = edition.build(target, make_zip=True)
    return target, files


def _texts(target: Path):
    """(name, text) of every file of the edition and every member of its zip."""
    for path in sorted(p for p in target.rglob("*") if p.is_file()):
        yield str(path.relative_to(target)), path.read_bytes().decode("utf-8", errors="replace")
    archive = target.with_name(target.name + ".zip")
    if not archive.exists():
        return
    with zipfile.ZipFile(archive) as zf:
        for info in zf.infolist():
            yield f"zip:{info.filename}", zf.read(info).decode("utf-8", errors="replace")


def test_the_edition_holds_what_students_need_and_nothing_else(built):
    target, files = built
    top = sorted({p.relative_to(target).parts[0] for p in files})
    assert top == sorted([".student-edition", "README.md", "course.py", "course_lib", "environment.txt", "exercises",
                          "notebooks", "pyproject.toml", "tests"])
    assert sorted(p.name for p in (target / "tests").iterdir()) == ["__init__.py", "test_kit.py"]
    assert (target / "course_lib" / "datasets" / "registry.py").is_file()
    assert sorted(p.name for p in (target / "notebooks").iterdir()) == [p.name for p in edition.lecture_notebooks()]
    assert (target / "exercises" / "assignment2" / "assignment2.ipynb").is_file()
    for path in edition.lecture_notebooks():
        source = nbformat.read(path, as_version=4)
        student = nbformat.read(target / "notebooks" / path.name, as_version=4)
        tagged = sum(edition.is_solution(c) for c in source.cells)
        assert len(student.cells) == len(source.cells) - tagged and not any(map(edition.is_solution, student.cells))
        assert "collapsed cell" not in "".join(c.source for c in student.cells if c.cell_type == "markdown")
    readme = (target / "README.md").read_text(encoding="utf-8")
    assert "python3 course.py lab" in readme and "python3 course.py test" in readme and "| 16 |" in readme


def test_a_module_that_marks_itself_instructor_only_is_left_out(tmp_path):
    fake = tmp_path / "kit"
    for name in ("course_lib", "exercises", "notebooks"):
        (fake / name).mkdir(parents=True)
    (fake / "course_lib" / "key.py").write_text(f"{edition.INSTRUCTOR_ONLY}\nANSWER = 0.023\n")
    (fake / "course_lib" / "public.py").write_text("X = 1\n")
    assert [p.name for p in edition.library_files(fake)] == ["public.py"]


ANSWER_NAMES = ("Z_m", "Z_max_m", "uv_undistorted_px", "P_cam_m", "P_new_m")


def _about_assignment(name: str, text: str) -> bool:
    return any(w in name for w in ("assignment", "camera")) or any(w in text for w in ANSWER_NAMES)


def _short(v: float) -> bool:
    return len(f"{abs(v):.12g}".replace(".", "").lstrip("0").rstrip("0")) <= 2


def _stated(text: str, v: float) -> list[str]:
    """A value of two significant digits (Q1's depths) where it is stated as one: behind '=' or ':', or
    followed by its unit m ("4.6" as a figure's size is not the answer)."""
    forms = "|".join(re.escape(f) for f in sorted(checks.renderings(v), key=len, reverse=True))
    pattern = rf"(?:[=:]\s*\[?\s*(?:{forms})(?![\d.])|(?<![\d.\-])(?:{forms})(?![\d.])\s*m\b)"
    return re.findall(pattern, text)


def key_hits(target: Path, values, matrices) -> list[tuple[str, str]]:
    """Every place the edition shows a value of the key. Where a file is about the assignment (its
    camera notebook and module, the released exercises, a text naming an answer variable), every
    rendering counts; elsewhere those of 5 significant digits or more ("0.34" or "289.0" occur by
    chance in a lecture's output). A two-digit value counts where it is stated as a value."""
    long = [v for v in values if not _short(v)]
    found = []
    for name, text in _texts(target):
        about = _about_assignment(name, text)
        hits = checks.find_values(text, long, matrices=matrices, min_digits=0 if about else 5)
        hits += [h for v in values if _short(v) and checks.find_values(text, [v]) for h in _stated(text, v)]
        found += [(name, h) for h in hits]
    return found


def test_no_expected_value_of_assignment2_is_anywhere_in_the_edition(built):
    target, _ = built
    values, matrices, sources = assignment2_key()
    assert len(values) >= 16 and sources, "the key gave too few values to scan for"  # 2 depths, 16 coordinates
    found = key_hits(target, values, matrices)
    assert found == [], f"expected values of Assignment 2 (key from {sources}) found in the edition: {found[:10]}"


def test_the_scan_would_see_a_planted_key(tmp_path):
    values, matrices, _ = assignment2_key()
    planted = {"notebooks/03_x.ipynb": f"x = {values[2]:.5f}", "README.md": f"Z = {values[0]:.4f} m",
               "exercises/a/n.ipynb": f"uv = {np.round(values[2:4], 2).tolist()}", "course_lib/m.py": f"{values[3]:.5e}",
               "course_lib/k.json": json.dumps({"K": np.asarray(matrices[0]).tolist()}),
               "tests/t.py": f"Z_max_m: {values[1]}"}
    for name, text in planted.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert sorted({n for n, _ in key_hits(tmp_path, values, matrices)}) == sorted(planted)
    (tmp_path / "notebooks" / "04_y.ipynb").write_text("figsize=(7.5, 4.6), relative step 0.34, 289.0 px")
    assert "notebooks/04_y.ipynb" not in {n for n, _ in key_hits(tmp_path, values, matrices)}


def test_no_model_solution_source_is_in_the_edition(built):
    """No line of a model answer in the notebooks, the exercises or the README; in the library (where
    a generic line such as `a = np.abs(u)` may stand anywhere), no model answer whole."""
    target, _ = built
    cells = solution_cells()
    assert len(cells) == 55 and all(lns for _, lns in cells), "a model solution with no line of its own"
    lines = [(nb, ln) for nb, lns in cells for ln in lns]
    found = []
    for name, text in _texts(target):
        flat = " ".join(text.replace("\\n", "\n").replace('\\"', '"').split())
        if "course_lib/" in name:
            found += [(name, nb) for nb, lns in cells if len(lns) > 1 and " ".join(lns) in flat]
        else:
            found += [(name, ln) for _, ln in lines if ln in flat]
    assert found == [], f"model-solution code in the edition: {found[:5]}"


def test_practice_solutions_come_as_separate_notebooks_only_when_asked(tmp_path):
    target = tmp_path / "with-solutions"
    edition.build(target, with_practice_solutions=True)
    sols = sorted((target / "solutions").glob("*_solutions.ipynb"))
    assert [p.name for p in sols] == [f"{p.stem}_solutions.ipynb" for p in edition.lecture_notebooks()
                                      if any(map(edition.is_solution, nbformat.read(p, as_version=4).cells))]
    nb = nbformat.read(sols[0], as_version=4)
    nbformat.validate(nb)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")
    text = "".join(c.source for c in nb.cells)
    assert "yourturn.check(" in text and "..." in text   # the exercise as posed, then its solution
    assert not (target / "solutions" / "assignment2").exists()
    values, matrices, _ = assignment2_key()
    assert key_hits(target, values, matrices) == []


def test_the_build_is_deterministic(built, tmp_path):
    target, files = built
    again = tmp_path / target.name
    files2 = edition.build(again, make_zip=True)
    assert [p.relative_to(again) for p in files2] == [p.relative_to(target) for p in files]
    for a, b in zip(files, files2):
        assert a.read_bytes() == b.read_bytes(), a
    assert target.with_name(target.name + ".zip").read_bytes() == again.with_name(again.name + ".zip").read_bytes()


def test_the_build_refuses_a_folder_that_is_not_an_edition(tmp_path):
    (tmp_path / "mine.txt").write_text("my work")
    with pytest.raises(edition.EditionError, match="not a student edition"):
        edition.build(tmp_path)
    assert (tmp_path / "mine.txt").read_text() == "my work"


def test_a_removed_solution_leaves_no_name_the_notebook_needs_later():
    """Names bound only in solution cells are not read by a later cell: the edition's notebooks run."""
    for path in edition.lecture_notebooks():
        cells = nbformat.read(path, as_version=4).cells
        only_in_solutions = set()
        for cell in cells:
            if cell.cell_type != "code":
                continue
            src = "\n".join(ln for ln in cell.source.splitlines() if not ln.lstrip().startswith(("%", "!")))
            tree = ast.parse(src)
            bound = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
            bound |= {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
            if edition.is_solution(cell):
                only_in_solutions |= bound
                continue
            read = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
            needed = (read - bound) & only_in_solutions
            assert not needed, f"{path.name}: a later cell reads {sorted(needed)}, bound only in a model solution"
            only_in_solutions -= bound


def test_the_student_course_py_has_two_commands(built):
    target, _ = built
    out = subprocess.run([sys.executable, str(target / "course.py")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "course.py lab" in out.stdout and "course.py test" in out.stdout
    assert "grade" not in out.stdout and "edition" not in out.stdout and "site" not in out.stdout
    for command in ("grade", "site", "data", "edition"):
        assert subprocess.run([sys.executable, str(target / "course.py"), command], capture_output=True,
                              timeout=60).returncode == 2


def test_the_student_test_suite_passes_in_the_edition(built):
    target, _ = built
    env = dict(os.environ, PYTHONPATH=str(target), MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-m", "unittest", "discover", "-s", "tests", "-t", "."], cwd=target,
                         env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "OK" in out.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_a_student_lab_on_the_edition_serves_nothing_of_solutions(built, tmp_path):
    target, _ = built
    port, token = _free_port(), secrets.token_hex(16)
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", f"--port={port}", "--ip=127.0.0.1",
           f"--ServerApp.root_dir={target}", f"--IdentityProvider.token={token}", "--ServerApp.open_browser=False"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")
    env = dict(os.environ, JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"), JUPYTER_DATA_DIR=str(tmp_path / "data"))
    lab = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}/api/contents"
    try:
        deadline = time.monotonic() + 60   # about 5 s on an idle machine, 25 s on a loaded one
        while time.monotonic() < deadline:
            try:
                if _get(f"{base}/notebooks?token={token}") == 200:
                    break
            except (urllib.error.URLError, ConnectionError, OSError):
                pass
            time.sleep(0.3)
        assert _get(f"{base}/notebooks?token={token}") == 200                      # the lab is up and serving
        assert _get(f"{base}/exercises/assignment2/assignment2.ipynb?token={token}") == 200
        for path in ("solutions/assignment2/assignment2.ipynb", "solutions", "../solutions/assignment2/assignment2.ipynb",
                     "tools/grade.py", "tests/test_grading.py"):
            assert _get(f"{base}/{path}?token={token}") == 404, path
    finally:
        lab.terminate()
        try:
            lab.wait(timeout=10)
        except subprocess.TimeoutExpired:
            lab.kill()
            lab.wait()
