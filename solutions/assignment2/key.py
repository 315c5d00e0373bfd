"""Assignment 2: the data as posed, the tolerances and the partial-credit policy (instructor only).

The grader (tools/grade.py) reads this file from the course's source folder, solutions/assignment2/;
nbgrader's release leaves it out (nbgrader_config.py), so students never get it. The expected values
are not stored: tools/grading_verdicts.py computes them from DATA with course_lib.camera.

Change the policy here, and only here; `python3 course.py grade autograde assignment2` then applies it
to every submission (README, "For instructors: partial credit").
"""

DATA = {
    # Q1: stereo camera, pixels as (row, column): the disparity d = u_L - u_R runs along the columns
    "baseline_m": 0.01, "focal_px": 460.0, "image_size_px": (460, 460),
    "left_px": (30.0, 300.0), "right_px": (30.0, 100.0), "baseline_axis": 1, "min_disparity_px": 1.0,
    # Q2: pinhole camera with radial-tangential distortion; pixel (u, v)
    "uv_observed_px": (200.0, 300.0), "k": (-0.046, 0.013, 0.012), "p": (-0.03, 0.02),
    "depth_m": 10.0, "fu_px": 264.9, "fv_px": 264.7, "du_px": 334.39, "dv_px": 183.39,
    "R": ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)), "t_m": (2.0, 5.0, 7.0),
}
"""The numbers of the questions, exactly as the notebook poses them (a test compares the two)."""

TOLERANCES = {"px": 0.01, "m": 1e-3}
"""Full marks within these (the assignment states them): a pixel within 0.01 px, a length within 1 mm."""

PARTIAL_CREDIT = {
    # part: {named mistake: share of the part's marks}. A mistake not listed earns nothing.
    "Q1(1)": {"units": 0.5, "sign": 0.5, "rounded too early": 0.5},
    "Q1(2)": {"units": 0.5, "rounded too early": 0.5},
    "Q2(2)": {"formula applied once": 0.5, "rounded too early": 0.5},
    "Q2(3) K": {"K transposed": 0.5},
    "Q2(3) P": {"units": 0.5, "sign": 0.5, "rounded too early": 0.5},
    "Q2(4)": {"units": 0.5, "sign": 0.5, "rounded too early": 0.5},
}
"""Named mistakes and their share of the marks. "units": off by a power of 1000 (or 100) in metres;
"sign": the whole answer negated; "rounded too early": the right value rounded to two or more
significant digits (each entry), or computed from intermediate results so rounded, and outside the
full-marks tolerance; "K transposed": K^T for K; "formula applied once": Q2(2) by the shortcut
notebook 15 shows to be wrong for calibrated coefficients."""

Q23_SPLIT = {"K": 4, "P": 6}
"""Q2(3)'s 10 marks: the intrinsic matrix 4, the back-projected point 6."""

SOLVER_CALLS = {
    "Q1(1)": ("stereo_depth", "disparity"), "Q1(2)": ("max_depth",),
    "Q2(2)": ("undistort_pixels", "undistort"), "Q2(3)": ("back_project", "intrinsic_matrix"),
    "Q2(4)": ("transform",),
}
"""course_lib.camera functions that solve a part: an answer cell calling one is flagged in the notes
(for the instructor to judge; the marks are not changed)."""
