"""Sample submissions of Assignment 2 made from the release version (for the grading tests and the
grading benchmark): the right answers worked by hand, written answers, and edits."""
from __future__ import annotations

from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parent.parent
A = "assignment2"

ANSWERS = {
    "q1_1_answer": "Z_m = focal_px * baseline_m / (left_px[1] - right_px[1])",
    "q1_2_answer": "Z_max_m = focal_px * baseline_m / 1.0",
    "q2_2_answer": ("xo, yo = (uv_observed_px[0] - du_px) / fu_px, (uv_observed_px[1] - dv_px) / fv_px\n"
                    "x, y = xo, yo\n"
                    "for _ in range(200):\n"
                    "    r2 = x * x + y * y\n"
                    "    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3\n"
                    "    x, y = ((xo - 2 * p1 * x * y - p2 * (r2 + 2 * x * x)) / rad,\n"
                    "            (yo - p1 * (r2 + 2 * y * y) - 2 * p2 * x * y) / rad)\n"
                    "uv_undistorted_px = np.array([fu_px * x + du_px, fv_px * y + dv_px])"),
    "q2_3_answer": ("K = np.array([[fu_px, 0, du_px], [0, fv_px, dv_px], [0, 0, 1]])\n"
                    "P_cam_m = depth_m * np.linalg.inv(K) @ np.append(uv_undistorted_px, 1.0)"),
    "q2_4_answer": "P_new_m = R @ P_cam_m + t_m",
}
"""Right answers, worked by hand (no course_lib call that solves the part)."""
WRITTEN = {"q1_3": "Matching fails on texture-less surfaces; resolution falls as Z^2.",
           "q2_1": "Lens curvature (radial); lens not parallel to the sensor (tangential)."}


def release_nb(root: Path = ROOT):
    return nbformat.read(root / "exercises" / A / f"{A}.ipynb", as_version=4)


def cell(nb, grade_id):
    return next(c for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == grade_id)


def submission(answers=None, written=True, blank=False, edit=None):
    """The release notebook with `answers` (grade_id -> code) in place of "# YOUR CODE HERE"."""
    nb = release_nb()
    chosen = {} if blank else dict(ANSWERS)
    for gid, code in {**chosen, **(answers or {})}.items():
        c = cell(nb, gid)
        if "# YOUR CODE HERE" not in c.source:
            raise ValueError(f"{gid} is not an answer cell of the release version")
        c.source = c.source.replace("# YOUR CODE HERE", code)
    if written and not blank:
        for gid, text in WRITTEN.items():
            cell(nb, gid).source = cell(nb, gid).source.replace("YOUR ANSWER HERE", text)
    if edit:
        edit(nb)
    return nb
