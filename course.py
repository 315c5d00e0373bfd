#!/usr/bin/env python3
"""The course kit's commands, on CPython 3.11 to 3.14.

    python3 course.py lab     set up .venv from environment.txt, open JupyterLab at the first notebook
    python3 course.py test    set up .venv from environment-dev.txt, then run every test (library,
                              notebooks, grading, browser); --install-browser lets it apt-get chromium
    python3 course.py data    download and verify every data file the kit uses (into the user's cache)
    python3 course.py site    build the course as a static web site in build/site (stored outputs, no execution)

    python3 course.py grade ...   instructors: grade an assignment with nbgrader (README, "For instructors");
                                  `grade lab` opens the instructor's JupyterLab (formgrader)
    python3 course.py edition DIR [--zip] [--with-practice-solutions]
                                  instructors: the student edition (no solutions, no answer keys) in DIR
    python3 course.py hub ...     instructors: the whole course on one JupyterHub (README, "a course on a hub")

Extra arguments after `test` go to pytest (e.g. `python3 course.py test tests/test_optim.py -x`); the
tests run on two cores (`-n 0` runs them in one process). COURSE_CHECK_WHEELS=1 makes the wheel check
ask the package registry even where the pins are those it last verified.
"""
from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
STAMP = VENV / ".environment-stamp"
SUPPORTED_PYTHONS = ((3, 11), (3, 12), (3, 13), (3, 14))
"""CPython versions with wheels for every pin on Linux x86_64, macOS arm64/x86_64 and Windows."""


def check_python(version=None) -> str | None:
    """None when this Python is supported, else the one line that says what to do.
    (COURSE_FAKE_PYTHON=3.10 pretends another version: how the tests see the refusal.)"""
    fake = os.environ.get("COURSE_FAKE_PYTHON", "")
    if version is None and re.fullmatch(r"\d+\.\d+", fake):
        version = tuple(int(x) for x in fake.split("."))
    v = tuple(sys.version_info[:2] if version is None else version[:2])
    if v in SUPPORTED_PYTHONS:
        return None
    lo, hi = SUPPORTED_PYTHONS[0], SUPPORTED_PYTHONS[-1]
    return (f"course.py: Python {v[0]}.{v[1]} is not supported; use Python {lo[0]}.{lo[1]} to {hi[0]}.{hi[1]} "
            f"(https://www.python.org/downloads/ or your system's package manager), e.g. "
            f"`python{hi[0]}.{hi[1]} course.py lab`.")


def venv_python() -> Path:
    if os.name == "nt":
        return VENV / "Scripts" / "python.exe"
    return VENV / "bin" / "python"


def _fingerprint(requirements: str) -> str:
    h = hashlib.sha256(requirements.encode())
    for name in ("environment.txt", "environment-dev.txt", "pyproject.toml"):
        if (ROOT / name).exists():
            h.update((ROOT / name).read_bytes())
    h.update(sys.version.encode())
    return h.hexdigest()


def setup(requirements: str = "environment.txt") -> Path:
    """Create .venv and install `requirements` into it (skipped when nothing changed; the
    maintainers' environment-dev.txt includes the students' environment.txt)."""
    problem = check_python()
    if problem:
        sys.exit(problem)
    py = venv_python()
    if not py.exists():
        print(f"course.py: creating the virtual environment {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    done = STAMP.read_text().split() if STAMP.exists() else []
    wanted = {_fingerprint(requirements)}
    if requirements == "environment.txt":
        wanted.add(_fingerprint("environment-dev.txt"))  # the dev set holds the student set
    if wanted & set(done):
        return py
    t0 = time.perf_counter()
    print(f"course.py: installing {requirements} (a minute or two the first time)", flush=True)
    quiet = ["-q"] if os.environ.get("CI") else []
    subprocess.run([str(py), "-m", "pip", "install", *quiet, "--upgrade", "pip"], cwd=ROOT, check=True)
    subprocess.run([str(py), "-m", "pip", "install", *quiet, "-r", requirements], cwd=ROOT, check=True)
    STAMP.write_text(_fingerprint(requirements))
    print(f"course.py: {requirements} installed ({time.perf_counter() - t0:.0f} s)", flush=True)
    return py


# The student's lab has no instructor tools: nbgrader's formgrader, "Create Assignment" and course list
# are switched off for this command only (the student's "Validate" and the assignment list stay).
# `python3 course.py grade lab` opens the instructor's lab with all of them.
STUDENT_DISABLED_LAB = ("@jupyter/nbgrader:formgrader", "@jupyter/nbgrader:create-assignment",
                        "@jupyter/nbgrader:course-list")
STUDENT_DISABLED_SERVER = ("nbgrader.server_extensions.formgrader", "nbgrader.server_extensions.course_list")


def student_lab_config(folder: Path) -> Path:
    """Write the student face's Jupyter config into `folder` (used as JUPYTER_CONFIG_PATH); return it."""
    import json

    (folder / "labconfig").mkdir(parents=True, exist_ok=True)
    (folder / "labconfig" / "page_config.json").write_text(
        json.dumps({"disabledExtensions": dict.fromkeys(STUDENT_DISABLED_LAB, True)}, indent=1))
    (folder / "jupyter_server_config.json").write_text(
        json.dumps({"ServerApp": {"jpserver_extensions": dict.fromkeys(STUDENT_DISABLED_SERVER, False)}}, indent=1))
    return folder


def lab(args: list[str]) -> int:
    import tempfile

    py = setup()
    # Serve the whole kit (notebooks/, exercises/) and open the first notebook in the browser.
    cmd = [str(py), "-m", "jupyterlab", f"--ServerApp.root_dir={ROOT}",
           "--LabApp.default_url=/lab/tree/notebooks/00_welcome.ipynb", *args]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")
    print("course.py: starting JupyterLab:", " ".join(cmd[2:]), flush=True)
    with tempfile.TemporaryDirectory(prefix="course-lab-") as tmp:
        extra = os.pathsep.join(p for p in (str(student_lab_config(Path(tmp))),
                                            os.environ.get("JUPYTER_CONFIG_PATH", "")) if p)
        # The venv's scripts first on PATH (nbgrader's validate shells out to them); the user's own
        # Jupyter config is left as it is: the student face only adds a config folder in front.
        env = dict(os.environ, PATH=str(py.parent) + os.pathsep + os.environ.get("PATH", ""),
                   JUPYTER_CONFIG_PATH=extra)
        return subprocess.call(cmd, cwd=ROOT, env=env)


# Two workers (the machines CI runs on have two cores). conftest.py groups the tests: each notebook's
# cells and each file's tests in one worker, in order; the browser tests together in one worker;
# the longest groups first (hence no reordering by group size). `-n 0` after `test` runs serially.
PARALLEL = ("-n", "2", "--dist", "loadgroup", "--no-loadscope-reorder")


def test(args: list[str]) -> int:
    install_browser = "--install-browser" in args
    args = [a for a in args if a != "--install-browser"]
    py = setup("environment-dev.txt")
    env = dict(os.environ)
    # Notebook kernels started by nbval inherit this environment: they must keep their inline backend.
    env.pop("MPLBACKEND", None)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    browser = ROOT / "tests" / "e2e" / "browser.py"
    if browser.exists():
        # Installs Debian's chromium only with --install-browser or under CI=true; else says how.
        rc = subprocess.call([str(py), str(browser), "--ensure", *(["--install-browser"] if install_browser else [])],
                             cwd=ROOT, env=env)
        if rc != 0 and env.get("CI"):
            return rc
    return subprocess.call([str(py), "-m", "pytest", *PARALLEL, *args], cwd=ROOT, env=env)


def data(args: list[str]) -> int:
    """Fetch every registered data file (verified), one line and progress bar per file."""
    py = setup()
    code = ("import sys\nfrom course_lib import datasets\ntry:\n    datasets.fetch_all()\n"
            "except datasets.DataNotFoundError as exc:\n    sys.exit(f'course.py data: {exc}')\n")
    try:
        return subprocess.call([str(py), "-c", code, *args], cwd=ROOT)
    except KeyboardInterrupt:
        return 130


def grade(args: list[str]) -> int:
    """Instructor grading with nbgrader (tools/grade.py: release, collect, autograde, mark, export, feedback).

    Grading runs only in the bubblewrap sandbox: with --install-sandbox (anywhere in the arguments) or
    under CI=true, tools/grade.py installs it with apt-get when it is missing; otherwise `autograde`
    stops with one line giving the command."""
    py = setup()
    flags = [a for a in args if a == "--install-sandbox"]
    rest = [a for a in args if a != "--install-sandbox"]
    return subprocess.call([str(py), str(ROOT / "tools" / "grade.py"), *flags[:1], *rest], cwd=ROOT)


def hub(args: list[str]) -> int:
    """A course on one JupyterHub (tools/hub.py): the hub from a class list; release, collect, feedback."""
    py = setup()
    try:
        return subprocess.call([str(py), str(ROOT / "tools" / "hub.py"), *args], cwd=ROOT)
    except KeyboardInterrupt:  # tools/hub.py stops the hub and every server itself
        return 130


def site(args: list[str]) -> int:
    """The static course site from the notebooks' stored outputs (tools/build_site.py)."""
    py = setup("environment-dev.txt")
    return subprocess.call([str(py), str(ROOT / "tools" / "build_site.py"), *args], cwd=ROOT)


def edition(args: list[str]) -> int:
    """The student edition in a folder (and a zip): tools/edition.py, run with this Python (nbformat)."""
    try:
        import nbformat  # noqa: F401  (the tool needs it; the venv has it)
        py = Path(sys.executable)
    except ImportError:
        py = setup()
    return subprocess.call([str(py), str(ROOT / "tools" / "edition.py"), *args], cwd=ROOT)


def main(argv: list[str]) -> int:
    commands = {"lab": lab, "test": test, "grade": grade, "data": data, "site": site, "edition": edition,
                "hub": hub}
    if not argv or argv[0] not in (*commands, "setup"):
        print(__doc__)
        return 2
    problem = check_python()
    if problem:
        print(problem, file=sys.stderr)
        return 1
    command, rest = argv[0], argv[1:]
    if command == "setup":
        setup("environment-dev.txt" if "--dev" in rest else "environment.txt")
        return 0
    return commands[command](rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
