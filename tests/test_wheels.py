"""Every pinned requirement has a wheel for every supported Python on every platform students use.

Asks the package registry with `pip download --only-binary=:all: --no-deps` (one pip run per Python
and platform, four at a time; a failing run is retried package by package to name each missing
wheel). Marked `registry`: skipped where the registry cannot be reached, failing under CI=true.
The registry is asked only when the environment*.txt files or the Pythons and platforms differ from
those of the last verified result, tests/wheels_verified.json (their SHA-256, committed with it;
a successful check rewrites it: commit it with the pins), or when COURSE_CHECK_WHEELS=1.
Also: course.py refuses an unsupported Python in one line, before it creates .venv.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent
VERIFIED = ROOT / "tests" / "wheels_verified.json"

PLATFORMS = {
    # name: (pip --platform tags, marker environment)
    "Linux x86_64": (("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
                     dict(sys_platform="linux", platform_system="Linux", platform_machine="x86_64", os_name="posix")),
    "macOS arm64": (("macosx_14_0_arm64", "macosx_11_0_arm64"),
                    dict(sys_platform="darwin", platform_system="Darwin", platform_machine="arm64", os_name="posix")),
    "macOS x86_64": (("macosx_14_0_x86_64", "macosx_10_13_x86_64"),
                     dict(sys_platform="darwin", platform_system="Darwin", platform_machine="x86_64", os_name="posix")),
    "Windows x86_64": (("win_amd64",),
                       dict(sys_platform="win32", platform_system="Windows", platform_machine="AMD64", os_name="nt")),
}


def _course():
    spec = importlib.util.spec_from_file_location("course_script", ROOT / "course.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pinned_requirements(path: Path) -> list[Requirement]:
    """The `name==version` lines of a requirements file, following `-r` includes."""
    out = []
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or line.startswith("-e"):
            continue
        if line.startswith("-r"):
            out += pinned_requirements(path.parent / line[2:].strip())
            continue
        out.append(Requirement(line))
    return out


def _applies(req: Requirement, python: tuple, env: dict) -> bool:
    if req.marker is None:
        return True
    full = dict(env, python_version=f"{python[0]}.{python[1]}", python_full_version=f"{python[0]}.{python[1]}.0",
                implementation_name="cpython", platform_python_implementation="CPython")
    return Marker(str(req.marker)).evaluate(full)


def _pip_download(reqs: list[str], python: tuple, tags: tuple, dest: Path) -> subprocess.CompletedProcess:
    py = f"{python[0]}{python[1]}"
    cmd = [sys.executable, "-m", "pip", "download", "--only-binary=:all:", "--no-deps", "--quiet",
           "--disable-pip-version-check", "--python-version", f"{python[0]}.{python[1]}", "--implementation", "cp",
           "--abi", f"cp{py}", "--abi", "abi3", "--abi", "none", "-d", str(dest)]
    for t in tags:
        cmd += ["--platform", t]
    return subprocess.run(cmd + reqs, capture_output=True, text=True, timeout=900)


def _missing_for(python, platform, reqs, dest) -> list[str]:
    """Packages without a wheel for (python, platform): one batched pip run, then one per package."""
    tags, _ = PLATFORMS[platform]
    if _pip_download(reqs, python, tags, dest).returncode == 0:
        return []
    return [r for r in reqs if _pip_download([r], python, tags, dest).returncode != 0]


def _registry_reachable() -> bool:
    try:
        r = subprocess.run([sys.executable, "-m", "pip", "index", "versions", "pooch", "--disable-pip-version-check"],
                           capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return False
    return r.returncode == 0 and "pooch" in r.stdout


def wheel_matrix(root: Path = ROOT, platforms: dict = PLATFORMS) -> dict:
    """What a wheel check verifies: the environment files of `root` (their SHA-256), the pins they
    give, the supported Pythons and the platforms' tags. A verified result is this dict, saved."""
    h = hashlib.sha256()
    for path in sorted(root.glob("environment*.txt")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return {"environment_sha256": h.hexdigest(),
            "pins": [str(r) for r in pinned_requirements(root / "environment-dev.txt")],
            "pythons": [f"{p[0]}.{p[1]}" for p in _course().SUPPORTED_PYTHONS],
            "platforms": {name: list(tags) for name, (tags, _) in platforms.items()}}


def _missing_wheels(tmp_path) -> list[str]:
    reqs = pinned_requirements(ROOT / "environment-dev.txt")
    assert {r.name.lower() for r in reqs} >= {"numpy", "scipy", "jupyterlab", "pooch", "pytest"}
    jobs = []
    for python in _course().SUPPORTED_PYTHONS:
        for platform, (_, env) in PLATFORMS.items():
            applicable = [f"{r.name}{r.specifier}" for r in reqs if _applies(r, python, env)]
            jobs.append((python, platform, applicable, tmp_path / f"{python[0]}{python[1]}-{platform.replace(' ', '_')}"))
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda j: (j[0], j[1], _missing_for(*j)), jobs))
    return [f"{pkg} has no wheel for Python {py[0]}.{py[1]} on {plat}" for py, plat, pkgs in results for pkg in pkgs]


@pytest.mark.registry
def test_every_pin_has_a_wheel_for_every_supported_python_and_platform(tmp_path):
    matrix = wheel_matrix()
    record = json.loads(VERIFIED.read_text()) if VERIFIED.exists() else {}
    asked = os.environ.get("COURSE_CHECK_WHEELS", "").lower() in ("1", "true", "yes")
    if not asked and {k: record.get(k) for k in matrix} == matrix:
        # these very files were verified: the record says no wheel was missing for any of their pins
        assert record.get("missing") == [] and record.get("verified_utc"), record
        return
    if not _registry_reachable():
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("CI=true but the package registry cannot be reached (pip index versions pooch failed)")
        pytest.skip("the package registry cannot be reached (pip index versions pooch failed)")
    missing = _missing_wheels(tmp_path)
    assert not missing, "\n".join(missing)
    import datetime

    VERIFIED.write_text(json.dumps({**matrix, "missing": missing,
                                    "verified_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")},
                                   indent=1) + "\n")


def test_the_registry_is_asked_again_when_an_environment_file_or_platform_changes(tmp_path):
    """The verified record matches only the very files and platforms it was made for: an edited
    environment file (even a comment) or another platform gives another matrix."""
    base = wheel_matrix()
    for path in ROOT.glob("environment*.txt"):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    assert wheel_matrix(tmp_path) == base
    with open(tmp_path / "environment-dev.txt", "a") as f:
        f.write("# a comment\n")
    assert wheel_matrix(tmp_path)["environment_sha256"] != base["environment_sha256"]
    (tmp_path / "environment-dev.txt").write_bytes((ROOT / "environment-dev.txt").read_bytes())
    (tmp_path / "environment.txt").write_text((ROOT / "environment.txt").read_text().replace("numpy==", "numpy==9"))
    changed = wheel_matrix(tmp_path)
    assert changed["environment_sha256"] != base["environment_sha256"] and changed["pins"] != base["pins"]
    other = wheel_matrix(platforms={**PLATFORMS, "Linux arm64": (("manylinux_2_28_aarch64",), {})})
    assert other["platforms"] != base["platforms"]


def test_pins_are_exact_and_split_between_students_and_maintainers():
    """environment.txt: what lectures and grading need; environment-dev.txt adds the test tools."""
    student = {r.name.lower() for r in pinned_requirements(ROOT / "environment.txt")}
    dev = {r.name.lower() for r in pinned_requirements(ROOT / "environment-dev.txt")}
    for r in pinned_requirements(ROOT / "environment-dev.txt"):
        assert len(r.specifier) == 1 and next(iter(r.specifier)).operator == "==", f"not pinned with ==: {r}"
    assert {"jupyterlab", "numpy", "scipy", "matplotlib", "nbgrader", "pooch", "georinex"} <= student
    assert not student & {"pytest", "nbval", "hypothesis", "playwright", "gtsam", "pyrtklib", "allantools"}
    assert {"pytest", "nbval", "hypothesis", "playwright", "gtsam", "pyrtklib", "allantools"} <= dev
    assert student < dev
    assert "-r environment.txt" in (ROOT / "environment-dev.txt").read_text()


@pytest.mark.parametrize("version", [(3, 10), (3, 15)])
def test_course_py_refuses_an_unsupported_python_in_one_line(version, tmp_path):
    """The check runs before .venv is created: with the interpreter's version faked, `course.py lab`
    stops with exit code 1, one line naming the supported range and where to get Python, no .venv."""
    kit = tmp_path / "kit"
    kit.mkdir()
    (kit / "course.py").write_text((ROOT / "course.py").read_text())
    line = _course().check_python(version)
    assert "\n" not in line and re.search(rf"Python {version[0]}\.{version[1]} is not supported; use Python 3\.11 to 3\.14", line)
    assert "python.org/downloads" in line
    assert _course().check_python() is None  # this interpreter is supported
    # the whole command: refused before anything is created
    env = dict(os.environ, COURSE_FAKE_PYTHON=f"{version[0]}.{version[1]}")
    run = subprocess.run([sys.executable, str(kit / "course.py"), "lab"], capture_output=True, text=True, env=env,
                         cwd=kit, timeout=60)
    assert run.returncode == 1 and run.stdout == ""
    assert run.stderr.strip().count("\n") == 0 and "is not supported" in run.stderr
    assert not (kit / ".venv").exists()
