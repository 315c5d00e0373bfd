"""course_lib: the small shared library of *Estimation for Navigation: from least squares to factor graphs*.

Floors (imports only go down; CONTRIBUTING.md):
  1   maths       lsq, optim, robust, rotations
  2a  models      geodesy, gnss, gnss_broadcast, gnss_corrections, process, imu, imu_calibration, ins, camera
  2b  estimators  kalman (package, with the GNSS EKF), gnss_ins, fgo (package), rtk
  3   data        scenarios, datasets (package: formats and fetch), studies (estimators compared)
  side            plots, widgets (matplotlib / ipywidgets), checks, checks_camera, checks_assignment2, yourturn (exercises)

`import course_lib` is light: submodules are imported on first use (``course_lib.optim`` ...).
"""
from __future__ import annotations

import importlib

__version__ = "0.1.0"

DEFAULT_SEED = 2021
"""The seed every notebook starts from (the year of the ICRA paper the course ends with)."""

def _submodules() -> tuple[str, ...]:
    """The public modules and packages of course_lib (every file or folder not starting with _)."""
    import pkgutil

    return tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")))


def __getattr__(name):  # lazy submodules: course_lib.fgo does not import matplotlib
    if not name.startswith("_") and name in _submodules():
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'course_lib' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_submodules()))


def notebook_setup(seed: int = DEFAULT_SEED, *, check_environment: bool = True):
    """Prepare a notebook: plot style, print precision, environment check; return a seeded RNG.

    Every notebook's first code cell calls this::

        import course_lib
        rng = course_lib.notebook_setup()

    Prints one line: either that the environment matches environment.txt, or which package is
    missing or of another version and the exact command that fixes it.
    """
    import numpy as np

    from . import plots
    from ._environment import environment_report

    plots.use_course_style()
    np.set_printoptions(precision=4, suppress=True, linewidth=100)
    if check_environment:
        print(environment_report())
    return np.random.default_rng(seed)
