"""The student's check of this folder: `python3 course.py test` (Python's unittest, a few seconds).

It checks the environment (a supported Python, the packages pinned in environment.txt, this
folder's course_lib) and the library against independent references (scipy, filterpy), and that
every "Your turn" exercise of the notebooks answers. A failure says what to do.
"""
from __future__ import annotations

import importlib
import importlib.metadata
import json
import re
import sys
import unittest
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
KEY = re.compile(r"yourturn\.check\(\s*[\"']([0-9]{2}\.\w+)[\"']")
FIX = "run `python3 course.py lab` once (it reinstalls environment.txt into .venv), then try again"


def pinned() -> dict[str, str]:
    """name -> version of every `name==version` line of environment.txt."""
    out = {}
    for line in (ROOT / "environment.txt").read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\s*([A-Za-z0-9_.\-]+)==([^\s;#]+)", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


class Environment(unittest.TestCase):
    def test_python_is_supported(self):
        sys.path.insert(0, str(ROOT))
        try:
            course = importlib.import_module("course")
        finally:
            sys.path.remove(str(ROOT))
        self.assertIsNone(course.check_python(), course.check_python())

    def test_the_pinned_packages_are_installed(self):
        wrong = []
        for name, version in pinned().items():
            try:
                have = importlib.metadata.version(name)
            except importlib.metadata.PackageNotFoundError:
                have = "not installed"
            if have != version:
                wrong.append(f"{name} {have} (environment.txt pins {version})")
        self.assertEqual(wrong, [], f"packages differ from environment.txt: {'; '.join(wrong)}: {FIX}")

    def test_course_lib_is_this_folders(self):
        import course_lib

        where = Path(course_lib.__file__).resolve().parent
        self.assertEqual(where, ROOT / "course_lib", f"Python imports course_lib from {where}, not from this "
                                                     f"folder: {FIX}")


class Library(unittest.TestCase):
    def test_weighted_least_squares_against_scipy(self):
        from scipy.linalg import lstsq

        from course_lib import lsq

        rng = np.random.default_rng(1)
        H, z, sigma = rng.normal(size=(12, 3)), rng.normal(size=12), np.geomspace(0.1, 3.0, 12)
        ours = lsq.solve(H, z, Sigma=sigma ** 2).x
        ref = lstsq(H / sigma[:, None], z / sigma)[0]
        np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-12)

    def test_gauss_newton_against_scipy(self):
        from scipy.optimize import least_squares

        from course_lib import optim

        problem = optim.example_problem()
        ours = optim.gauss_newton(problem.residual, problem.jacobian, problem.x0_m)
        ref = least_squares(problem.residual, problem.x0_m, jac=problem.jacobian, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        self.assertTrue(ours.converged)
        np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)   # metres: both stopped at their tolerances

    def test_kalman_filter_against_filterpy(self):
        from filterpy.kalman import KalmanFilter as Reference

        from course_lib import kalman

        F, Q = np.array([[1.0, 1.0], [0.0, 1.0]]), kalman.white_acceleration_q(1.0, 0.5)
        H, R = np.array([[1.0, 0.0]]), np.array([[4.0]])
        ours = kalman.KalmanFilter([0.0, 1.0], np.eye(2) * 10.0, F=F, Q=Q, H=H, R=R)
        ref = Reference(dim_x=2, dim_z=1)
        ref.x, ref.P, ref.F, ref.Q, ref.H, ref.R = np.array([0.0, 1.0]), np.eye(2) * 10.0, F, Q, H, R
        for z in np.random.default_rng(2).normal(size=20).cumsum():
            ours.predict()
            ours.update([z])
            ref.predict()
            ref.update(np.array([z]))
        np.testing.assert_allclose(ours.x, ref.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)

    def test_geodesy_round_trip(self):
        from course_lib import geodesy

        lla = np.array([22.3, 114.17, 35.0])
        np.testing.assert_allclose(geodesy.ecef_to_lla(geodesy.lla_to_ecef(lla)), lla, atol=1e-8)

    def test_the_data_registry_is_there(self):
        from course_lib import datasets

        self.assertGreater(len(datasets.REGISTRY), 0)
        for name, (sha, *_rest) in datasets.REGISTRY.items():
            self.assertRegex(sha, r"^[0-9a-f]{64}$", name)


class Exercises(unittest.TestCase):
    def test_every_exercise_of_the_notebooks_answers(self):
        from course_lib import yourturn

        keys = set()
        for path in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
            for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
                keys.update(KEY.findall("".join(cell["source"])))
        self.assertGreater(len(keys), 0)
        for key in sorted(keys):
            v = yourturn.check(key, ..., quiet=True)
            self.assertFalse(v.answered, key)
            self.assertIn("not answered yet", v.message, key)
            self.assertIn("hint 2 of 2", yourturn.hint(key, quiet=True), key)


if __name__ == "__main__":
    unittest.main()
