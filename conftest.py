"""The kit's pytest setup, for every run (here, at the kit's root, so that notebooks/ holds only lectures).

- Notebooks that read the real data: they get it through course_lib.datasets.fetch (mirror, cache
  or a verified download); where it cannot be had they are skipped with the reason, and under
  CI=true they fail instead.
- One cache of the expensive studies per run (course_lib.studies, $COURSE_CACHE_DIR): a temporary
  folder of the user's, unless one is named, so a study that a notebook computes under nbval is
  read back by the browser's Run All of that notebook and by the library tests that assert on its
  table, and is computed once per run.
- With pytest-xdist (`course.py test` runs `-n 2 --dist loadgroup`): the cells of one notebook, and
  the tests of one file, stay in one worker in their order (one kernel, module fixtures built once);
  the browser tests share one worker (one JupyterLab server, one chromium). The longest groups are
  handed out first.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

NEEDS_DATA = {"09_kalman_filter.ipynb": ("real", "graphgnsslib", "gps_solution_TST"),
              "14_real_urban_canyon.ipynb": ("real", "graphgnsslib", "gps_solution_TST"),
              "16_rtk_carrier_phase.ipynb": ("real", "rtklib")}

ROOT = Path(__file__).resolve().parent
CACHE_ENV = "COURSE_CACHE_DIR"
BROWSER_GROUP = "browser"
# Work groups handed out first (the rest in collection order), the longest chain first:
# the browser tests (one worker for all), then the notebooks whose studies the others read back (in
# the order the browser reaches them).
FIRST = (BROWSER_GROUP, "notebooks/13_ekf_vs_fgo.ipynb", "notebooks/14_real_urban_canyon.ipynb")
_own_cache = pytest.StashKey[str]()


def pytest_configure(config):
    if os.environ.get(CACHE_ENV) or os.environ.get("PYTEST_XDIST_WORKER"):
        return  # a folder named by the user, or the one the controlling process made for this run
    folder = tempfile.mkdtemp(prefix="course-kit-cache-")  # the user's own (mode 0700), outside the kit
    os.environ[CACHE_ENV] = folder
    config.stash[_own_cache] = folder


def pytest_unconfigure(config):
    folder = config.stash.get(_own_cache, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
        if os.environ.get(CACHE_ENV) == folder:
            del os.environ[CACHE_ENV]


def _missing_reason(parts) -> str | None:
    from course_lib import datasets

    try:
        datasets.data_path(*parts)
    except datasets.DataNotFoundError as exc:
        return f"real data not available: {exc}"
    return None


def work_group(item) -> str:
    """The xdist group of a test: 'browser' for the browser tests, else its file (relative path)."""
    if item.get_closest_marker("e2e") is not None:
        return BROWSER_GROUP
    path = Path(str(item.fspath)).resolve()
    try:
        return path.relative_to(ROOT).as_posix()
    except ValueError:
        return path.as_posix()


@pytest.hookimpl(trylast=True)  # after pytest's own reordering by scoped parameters
def pytest_collection_modifyitems(config, items):
    xdist = config.pluginmanager.hasplugin("xdist")
    for item in items:
        if Path(str(item.fspath)).name in NEEDS_DATA:
            item.add_marker(pytest.mark.data)
        if xdist and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(work_group(item)))
    # stable: inside a group (and among the other groups) the collection order is kept
    rank = {g: i for i, g in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(work_group(item), len(FIRST)))


def pytest_runtest_setup(item):
    parts = NEEDS_DATA.get(Path(str(item.fspath)).name)
    if parts is None:
        return
    reason = _missing_reason(parts)
    if reason is None:
        return
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"CI=true but {reason}", pytrace=False)
    pytest.skip(reason)
