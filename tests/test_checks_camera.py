"""Assignment 2's checks on both sides: the student's check says only whether an answer is readable
(the same verdict for the right answer and wrong ones); the grader's verdicts (tools/grading_verdicts.py,
with solutions/assignment2/key.py) name the mistake, apply the partial-credit policy, never show the
expected value; and notebook 15's check-yourself questions. References: course_lib.camera's functions
on the key's data, the data cells of the release notebook, and values worked by hand."""
from __future__ import annotations

import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

from course_lib import camera
from course_lib.checks import leaks
from course_lib.checks_assignment2 import AUTO_PARTS, check_assignment2
from course_lib.checks_camera import check_yourself

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
from grading_verdicts import Assignment2, is_rounding_of, load_key  # noqa: E402

KEY = load_key(ROOT / "solutions" / "assignment2")
G = Assignment2(KEY)
D = KEY.DATA
K = camera.intrinsic_matrix(D["fu_px"], D["fv_px"], D["du_px"], D["dv_px"])
EXACT = camera.undistort_pixels(D["uv_observed_px"], K, D["k"], D["p"])
P = camera.back_project(EXACT, D["depth_m"], K)
R, t = np.array(D["R"]), np.array(D["t_m"])
Z = 460 * 0.01 / (300 - 100)      # Q1(1) by hand: f b / (u_L - u_R)
RIGHT = dict(Z_m=Z, Z_max_m=460 * 0.01 / 1.0, uv_undistorted_px=EXACT, K=K, P_cam_m=P, P_new_m=R @ P + t)
WRONG = {"Q1(1)": [dict(Z_m=v) for v in (Z * 1000, Z * 100, 4.6 * 200, 200 / 4.6, 0.05)],
         "Q1(2)": [dict(Z_max_m=v) for v in (0.01, 4600.0, 460.0, 9.2, 1.0)],
         "Q2(2)": [dict(uv_undistorted_px=v) for v in (np.array(D["uv_observed_px"]), EXACT[::-1], EXACT + 3,
                                                        -EXACT, EXACT * 10)],
         "Q2(3)": [dict(K=k_, P_cam_m=p_) for k_, p_ in ((K.T, P * 2), (np.linalg.inv(K), P / 10), (K, -P),
                                                         (K * 10, P * 1000), (K + 1, P + 1))],
         "Q2(4)": [dict(P_new_m=v) for v in (R.T @ P + t, R @ (P + t), P + t, R @ P, (R @ P + t) * 1000)]}


def test_the_key_poses_the_notebooks_numbers():
    nb = nbformat.read(ROOT / "exercises" / "assignment2" / "assignment2.ipynb", as_version=4)
    ns: dict = {}
    for gid in ("q1_data", "q2_data"):
        exec(next(c.source for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == gid),
             {"np": np}, ns)
    assert tuple(ns["left_px"]) == D["left_px"] and tuple(ns["right_px"]) == D["right_px"]
    assert ns["left_px"][1] - ns["right_px"][1] > 0  # d = u_L - u_R of notebook 15 is positive
    assert (ns["focal_px"], ns["baseline_m"]) == (D["focal_px"], D["baseline_m"])
    assert (ns["k1"], ns["k2"], ns["k3"]) == D["k"] and (ns["p1"], ns["p2"]) == D["p"]
    assert np.array_equal(ns["R"], R) and np.array_equal(ns["t_m"], t) and ns["depth_m"] == D["depth_m"]
    assert (ns["fu_px"], ns["fv_px"], ns["du_px"], ns["dv_px"]) == (D["fu_px"], D["fv_px"], D["du_px"], D["dv_px"])


@pytest.mark.parametrize("part", AUTO_PARTS)
def test_the_student_check_cannot_tell_right_from_wrong(part):
    right = check_assignment2(part, quiet=True, **RIGHT).message
    assert "readable" in right
    for wrong in WRONG[part]:
        assert check_assignment2(part, quiet=True, **{**RIGHT, **wrong}).message == right, wrong


def test_the_student_check_says_what_is_unreadable():
    assert "not answered" in check_assignment2("Q1(1)", Z_m=..., quiet=True).message
    assert "shape" in check_assignment2("Q2(2)", uv_undistorted_px=[1.0, 2.0, 3.0], quiet=True).message
    assert "NaN" in check_assignment2("Q2(4)", P_new_m=[np.nan, 0, 0], quiet=True).message
    assert "text" in check_assignment2("Q1(2)", Z_max_m="4.6", quiet=True).message


@pytest.mark.parametrize("part", AUTO_PARTS)
def test_grader_marks_right_answers_fully_and_never_shows_the_expected_value(part):
    assert G.marks(part, G.verdict(part, RIGHT)) == {"Q1(1)": 10, "Q1(2)": 5, "Q2(2)": 10, "Q2(3)": 10,
                                                        "Q2(4)": 7}[part]
    for wrong in WRONG[part]:
        j = G.verdict(part, {**RIGHT, **wrong})
        assert j.score < 1 and "Hint:" in j.message, (wrong, j.message)
        for value in G.expected()[part]:
            keep = np.ravel(value)[~np.isin(np.ravel(value), [0.0, 1.0, D["depth_m"], D["fu_px"], D["fv_px"],
                                                             D["du_px"], D["dv_px"]])]
            assert not leaks(j.message, keep), j.message


def test_partial_credit_follows_the_policy():
    share = KEY.PARTIAL_CREDIT
    assert G.verdict("Q1(1)", dict(Z_m=Z * 1000)).score == share["Q1(1)"]["units"]
    assert G.verdict("Q1(1)", dict(Z_m=-Z)).score == share["Q1(1)"]["sign"]
    assert G.verdict("Q2(3)", dict(K=K.T, P_cam_m=P, uv_undistorted_px=EXACT)).score == pytest.approx(
        (4 * share["Q2(3) K"]["K transposed"] + 6) / 10)
    once = camera.undistort_pixels(D["uv_observed_px"], K, D["k"], D["p"], method="once")
    assert G.verdict("Q2(2)", dict(uv_undistorted_px=once)).score == share["Q2(2)"]["formula applied once"]
    assert G.verdict("Q2(2)", dict(uv_undistorted_px=once), accept="either").score == 1


def test_rounded_too_early_is_a_rounding_not_a_band():
    for z in (0.025, 0.0275, 0.022):  # near 23 mm, but not 23 mm rounded
        assert G.verdict("Q1(1)", dict(Z_m=z)).score == 0, z
    assert G.verdict("Q2(3)", dict(K=K, P_cam_m=np.round(P, 2), uv_undistorted_px=EXACT)).mistake.endswith(
        "rounded too early")
    assert G.verdict("Q2(2)", dict(uv_undistorted_px=np.round(EXACT))).mistake == "rounded too early"
    assert is_rounding_of([190.0, 310.0], [186.52, 313.69], 0.01)      # two significant digits
    assert not is_rounding_of([200.0, 300.0], [186.52, 313.69], 0.01)  # one
    assert not is_rounding_of([188.0, 313.0], [186.52, 313.69], 0.01)


def test_follow_through_needs_a_plausible_point_and_shows_the_rotation():
    own = np.array([1.0, 2.0, 5.0])
    assert G.verdict("Q2(4)", dict(P_new_m=R @ own + t, P_cam_m=own)).score == 1
    assert G.verdict("Q2(4)", dict(P_new_m=t, P_cam_m=np.zeros(3))).score == 0           # P' = t
    on_axis = np.array([0.0, 0.0, 5.0])                                                  # R leaves it in place
    assert G.verdict("Q2(4)", dict(P_new_m=on_axis + t, P_cam_m=on_axis)).score == 0
    assert G.verdict("Q2(3)", dict(K=K, P_cam_m=np.zeros(3), uv_undistorted_px=np.zeros(2))).score == 0.4


def test_notebook_15_check_yourself():
    for q, right, wrong in ((1, 4, 2), (2, 0, 1.5), (3, "a", "b"), (4, "c", "a")):
        assert check_yourself(q, right, quiet=True).ok and not check_yourself(q, wrong, quiet=True).ok
        assert "not answered" in check_yourself(q, ..., quiet=True).message
