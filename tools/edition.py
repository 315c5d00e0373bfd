"""Build the student edition of the kit from this repository (the instructor's edition).

    python3 course.py edition DIR [--zip] [--with-practice-solutions]

DIR receives what students get, and nothing else:

- ``notebooks/``: the lecture notebooks without their model solutions (every code cell tagged
  ``solution`` is removed; the sentence that points to it now points to ``yourturn.hint``);
- ``course_lib/``: the library, without any module that marks itself instructor-only (a line
  ``# course-kit: instructor only``), e.g. a graded assignment's answer key;
- ``exercises/``: the released graded notebooks (nbgrader's student version);
- ``environment.txt``, ``pyproject.toml`` (so that ``pip install -e .`` installs ``course_lib``, the
  data registry included), a student ``course.py`` with two commands (``lab`` and ``test``), a small
  student test suite in ``tests/`` (the environment and the library against scipy and filterpy)
  and a student README.

No ``solutions/``, no grading tools, no instructor tests, no benchmarks. With
``--with-practice-solutions`` it adds, for each lecture, its practice exercises' model solutions
as a separate notebook ``solutions/NN_name_solutions.ipynb`` (for after a deadline). With ``--zip``
it also writes ``DIR.zip`` beside the folder. The build is deterministic: the same repository
gives the same files, byte for byte, and the same zip.
"""
from __future__ import annotations

import argparse
import ast
import os
import re
import shutil
import sys
import zipfile
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
INSTRUCTOR_ONLY = "# course-kit: instructor only"
SOLUTION_TAG = "solution"
TOP_FILES = ("environment.txt", "pyproject.toml")
STUDENT_TESTS = ROOT / "tools" / "edition_tests.py"
README_TEMPLATE = ROOT / "tools" / "edition_README.md"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
KEY = re.compile(r"yourturn\.check\(\s*[\"']([0-9]{2}\.\w+)[\"']")
POINTERS = (  # the lecture's sentence about the collapsed solution -> what the edition has instead
    (re.compile(r"A model solution is in the collapsed cell right after each exercise \(click its ⋯ to open it\): "
                r"try first\."),
     'The check gives a first hint; `yourturn.hint("NN.name")`, with the key the check cell uses, gives a second one.'),
    (re.compile(r"The collapsed cell after it\s+holds a model solution \(click to expand it\)\."),
     'The check gives a first hint; `yourturn.hint("NN.name")`, with the key the check cell uses, gives a second one.'),
)
# what the student course.py takes from the instructor's, verbatim (the set-up and the student lab)
COURSE_PY_PARTS = ("ROOT", "VENV", "STAMP", "SUPPORTED_PYTHONS", "check_python", "venv_python", "_fingerprint",
                   "setup", "STUDENT_DISABLED_LAB", "STUDENT_DISABLED_SERVER", "student_lab_config", "lab", "main")
STUDENT_COMMANDS = 'commands = {"lab": lab, "test": test}'
COMMANDS_LINE = re.compile(r"commands = \{[^}]*\}")


class EditionError(RuntimeError):
    """The edition cannot be built as asked (a target that is not an edition, a missing source)."""


def lecture_notebooks(root: Path = ROOT) -> list[Path]:
    return sorted((root / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def is_solution(cell) -> bool:
    return SOLUTION_TAG in cell.get("metadata", {}).get("tags", [])


def student_notebook(path: Path):
    """The lecture notebook without its model-solution cells (everything else as stored)."""
    nb = nbformat.read(path, as_version=4)
    nb.cells = [c for c in nb.cells if not is_solution(c)]
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for pattern, instead in POINTERS:
                cell.source = pattern.sub(instead, cell.source)
    return nb


def practice_solutions(path: Path):
    """The notebook of one lecture's model solutions: each exercise cell (as posed) and its solution,
    no outputs. None when the lecture has no exercises."""
    nb = nbformat.read(path, as_version=4)
    number, name = path.stem.split("_", 1)
    cells = [nbformat.v4.new_markdown_cell(
        f"# {number} · model solutions of the practice exercises\n\n"
        f"The solutions of the \"Your turn\" exercises of `notebooks/{path.name}`. Each one runs in that notebook: "
        "paste it into a new cell below its exercise (it uses the variables of the cells above).")]
    for i, cell in enumerate(nb.cells):
        if not is_solution(cell):
            continue
        keys = KEY.findall(cell.source)
        posed = nb.cells[i - 1] if i > 0 else None
        prompt = nb.cells[i - 2] if i > 1 and nb.cells[i - 2].cell_type == "markdown" else None
        cells.append(nbformat.v4.new_markdown_cell(f"## {', '.join(keys)}" + (f"\n\n{prompt.source}" if prompt else "")))
        if posed is not None and posed.cell_type == "code":
            cells.append(nbformat.v4.new_code_cell(posed.source))
        cells.append(nbformat.v4.new_code_cell(cell.source))
    if len(cells) == 1:
        return None
    for j, cell in enumerate(cells):
        cell.id = f"s{number}-{j:02d}"   # fixed ids: the build is deterministic
    out = nbformat.v4.new_notebook(cells=cells, metadata={k: nb.metadata[k] for k in ("kernelspec", "language_info")
                                                          if k in nb.metadata})
    out.nbformat_minor = nb.nbformat_minor
    return out


def student_course_py(root: Path = ROOT) -> str:
    """The student's course.py: the instructor's set-up and student lab, verbatim, with a student
    `test` and a `main` of two commands."""
    source = (root / "course.py").read_text(encoding="utf-8")
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    parts, imports = [], []
    body = tree.body
    for i, node in enumerate(body):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            imports.append(ast.get_source_segment(source, node))
            continue
        names = [node.name] if isinstance(node, (ast.FunctionDef, ast.ClassDef)) else \
            [t.id for t in getattr(node, "targets", [getattr(node, "target", None)]) if isinstance(t, ast.Name)]
        if not set(names) & set(COURSE_PY_PARTS):
            continue
        start = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
        while start > 1 and lines[start - 2].startswith("#"):   # the comment block just above
            start -= 1
        end = node.end_lineno
        nxt = body[i + 1] if i + 1 < len(body) else None
        if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant) \
                and isinstance(nxt.value.value, str):
            end = nxt.end_lineno                                  # the attribute docstring below it
        parts.append("".join(lines[start - 1:end]))
    found = {n for p in parts for n in COURSE_PY_PARTS if re.search(rf"^(def |){re.escape(n)}\b", p, re.M)}
    missing = sorted(set(COURSE_PY_PARTS) - found)
    if missing:
        raise EditionError(f"course.py has no {', '.join(missing)}: the student course.py is built from them")
    main_at = next(i for i, p in enumerate(parts) if p.lstrip().startswith("def main("))
    main = parts.pop(main_at)
    if not COMMANDS_LINE.search(main):
        raise EditionError("course.py's main has no `commands = {...}` table to restrict to lab and test")
    main = COMMANDS_LINE.sub(STUDENT_COMMANDS, main)
    header = ('#!/usr/bin/env python3\n"""The course\'s two commands, on CPython 3.11 to 3.14.\n\n'
              "    python3 course.py lab     set up .venv from environment.txt, open JupyterLab at the first notebook\n"
              "    python3 course.py test    check this environment and the library (a few seconds)\n"
              '"""\n')
    tail = '''

def test(args: list[str]) -> int:
    """Check the environment (Python, the pinned packages, this folder's course_lib) and the library
    against scipy and filterpy: tests/ in this folder, with Python's unittest."""
    py = setup()
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    return subprocess.call([str(py), "-m", "unittest", "discover", "-s", "tests", "-t", ".", *args], cwd=ROOT, env=env)
'''
    body = "".join(("\n\n" if p.lstrip().startswith(("def ", "#")) else "") + p.rstrip() + "\n" for p in parts)
    return (header + "from __future__ import annotations\n\n" + "\n".join(i for i in imports if "__future__" not in i)
            + "\n\n" + body + tail + "\n\n" + main.rstrip() + '\n\n\nif __name__ == "__main__":\n    sys.exit(main(sys.argv[1:]))\n')


def student_readme(root: Path = ROOT) -> str:
    """The student README: the template, with the README's notebook table."""
    readme = (root / "README.md").read_text(encoding="utf-8")
    m = re.search(r"^## The notebooks\n\n(\|.*?\n)(?=\n)", readme, re.S | re.M)
    if not m:
        raise EditionError("README.md has no notebook table under '## The notebooks'")
    return README_TEMPLATE.read_text(encoding="utf-8").replace("{notebook_table}", m.group(1).rstrip("\n"))


def library_files(root: Path = ROOT) -> list[Path]:
    """course_lib's files for students: every file except caches and instructor-only modules."""
    out = []
    for path in sorted((root / "course_lib").rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts or path.suffix in (".pyc", ".pyo"):
            continue
        if path.suffix == ".py" and INSTRUCTOR_ONLY in path.read_text(encoding="utf-8"):
            continue
        out.append(path)
    return out


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8", newline="\n")


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(src.read_bytes())


def _prepare(target: Path) -> None:
    """An empty target, or one this command built before (then it is replaced); nothing else is touched."""
    if target.exists():
        if not target.is_dir():
            raise EditionError(f"{target} exists and is not a folder")
        if any(target.iterdir()) and not (target / ".student-edition").exists():
            raise EditionError(f"{target} is not empty and is not a student edition: choose an empty or new folder")
        if target.resolve() in (ROOT.resolve(), *ROOT.resolve().parents):
            raise EditionError(f"{target} holds this repository: choose a folder outside it")
        shutil.rmtree(target)
    target.mkdir(parents=True)


def build(target: Path, *, with_practice_solutions: bool = False, make_zip: bool = False,
          root: Path = ROOT) -> list[Path]:
    """Write the student edition into `target` (and `target`.zip); return the files written, sorted."""
    target = Path(target)
    _prepare(target)
    _write(target / ".student-edition", "Built by `python3 course.py edition` from the instructor's repository.\n")
    for path in lecture_notebooks(root):
        _write(target / "notebooks" / path.name, nbformat.writes(student_notebook(path)) + "\n")
        if with_practice_solutions:
            sol = practice_solutions(path)
            if sol is not None:
                _write(target / "solutions" / f"{path.stem}_solutions.ipynb", nbformat.writes(sol) + "\n")
    for path in library_files(root):
        _copy(path, target / path.relative_to(root))
    released = root / "exercises"
    if not released.is_dir():
        raise EditionError(f"{released} is missing: release the graded assignments first (nbgrader)")
    for path in sorted(released.rglob("*")):
        if path.is_file() and ".ipynb_checkpoints" not in path.parts:
            _copy(path, target / path.relative_to(root))
    for name in TOP_FILES:
        _copy(root / name, target / name)
    _write(target / "course.py", student_course_py(root))
    os.chmod(target / "course.py", 0o755)
    _copy(STUDENT_TESTS, target / "tests" / "test_kit.py")
    _write(target / "tests" / "__init__.py", "")
    _write(target / "README.md", student_readme(root))
    files = sorted(p for p in target.rglob("*") if p.is_file())
    if make_zip:
        write_zip(target, files)
    return files


def write_zip(target: Path, files: list[Path]) -> Path:
    """DIR.zip beside DIR, members under DIR's name, fixed dates and modes (the same bytes every build)."""
    out = target.with_name(target.name + ".zip")
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for path in files:
            info = zipfile.ZipInfo(f"{target.name}/{path.relative_to(target).as_posix()}", date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if os.access(path, os.X_OK) else 0o644) << 16
            zf.writestr(info, path.read_bytes())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="course.py edition", description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", type=Path, help="the folder to write the student edition into (new or empty)")
    parser.add_argument("--zip", action="store_true", help="also write DIR.zip beside the folder")
    parser.add_argument("--with-practice-solutions", action="store_true",
                        help="add each lecture's practice solutions as solutions/NN_name_solutions.ipynb")
    args = parser.parse_args(argv)
    try:
        files = build(args.dir, with_practice_solutions=args.with_practice_solutions, make_zip=args.zip)
    except EditionError as exc:
        print(f"course.py edition: {exc}", file=sys.stderr)
        return 1
    size = sum(p.stat().st_size for p in files)
    print(f"course.py edition: {len(files)} files ({size / 1e6:.1f} MB) in {args.dir}"
          + (f", and {args.dir.name}.zip beside it" if args.zip else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
