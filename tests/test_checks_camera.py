"""The camera and Assignment 2 checkers of course_lib.checks: marks, hints for the common mistakes,
follow-through, the Q2(2) conventions, and robustness (never raise, never write to stderr)."""
from __future__ import annotations

import numpy as np
import pytest

from course_lib import camera
from course_lib.checks import ASSIGNMENT2, ASSIGNMENT2_MARKS, assignment2_marks, check_assignment2

A = ASSIGNMENT2
K = camera.intrinsic_matrix(A["fu_px"], A["fv_px"], A["du_px"], A["dv_px"])
EXACT = camera.undistort_pixels(A["uv_observed_px"], K, A["k"], A["p"])
ONCE = camera.undistort_pixels(A["uv_observed_px"], K, A["k"], A["p"], method="once")
R, t = np.array(A["R"]), np.array(A["t_m"])
P = camera.back_project(EXACT, A["depth_m"], K)
RIGHT = dict(Z_m=0.023, Z_max_m=4.6, uv_undistorted_px=EXACT, K=K, P_cam_m=P, P_new_m=R @ P + t)
PARTS = ("Q1(1)", "Q1(2)", "Q2(2)", "Q2(3)", "Q2(4)")


def test_marks_add_up_to_fifty():
    assert sum(ASSIGNMENT2_MARKS.values()) == 50


@pytest.mark.parametrize("part", PARTS)
def test_right_answers_earn_full_marks(part):
    assert assignment2_marks(part, **RIGHT) == ASSIGNMENT2_MARKS[part]


@pytest.mark.parametrize("part, answers, hint", [
    ("Q1(1)", dict(Z_m=-0.023), "a depth is positive"),
    ("Q1(1)", dict(Z_m=23.0), "not millimetres"),
    ("Q1(1)", dict(Z_m=float("inf")), "zero disparity"),
    ("Q1(2)", dict(Z_max_m=0.01), "minimum depth"),
    ("Q2(2)", dict(uv_undistorted_px=camera.distort(np.array(A["uv_observed_px"]), A["k"], A["p"])),
     "raw pixel coordinates"),
    ("Q2(2)", dict(uv_undistorted_px=camera.pixel_to_normalized(EXACT, K)), "normalized coordinates"),
    ("Q2(3)", dict(K=K.T, P_cam_m=P, uv_undistorted_px=EXACT), "transposed"),
    ("Q2(3)", dict(K=K, P_cam_m=P / 10, uv_undistorted_px=EXACT), "multiply by the depth"),
    ("Q2(4)", dict(P_new_m=R.T @ P + t, P_cam_m=P), "R^T instead of R"),
    ("Q2(4)", dict(P_new_m=R.T @ (P - t), P_cam_m=P), "inverse transform"),
])
def test_common_mistakes_get_their_hint_and_no_marks(part, answers, hint, capsys):
    v = check_assignment2(part, **answers)
    out = capsys.readouterr()
    assert hint in out.out and out.err == ""
    assert not v.ok
    if part != "Q2(3)":
        assert assignment2_marks(part, **answers) == 0


def test_q2_2_conventions_are_configurable():
    for accept, exact_marks, once_marks in (("either", 10, 10), ("exact", 10, 0), ("once", 0, 10)):
        assert assignment2_marks("Q2(2)", uv_undistorted_px=EXACT, accept=accept) == exact_marks
        assert assignment2_marks("Q2(2)", uv_undistorted_px=ONCE, accept=accept) == once_marks
    v = check_assignment2("Q2(2)", uv_undistorted_px=ONCE, accept="exact", quiet=True)
    assert "matches the convention 'once'" in v.message and "marks 'exact'" in v.message
    with pytest.raises(ValueError, match="accept must be"):
        assignment2_marks("Q2(2)", uv_undistorted_px=EXACT, accept="both")


def test_follow_through_uses_the_students_previous_answers():
    uv_wrong = np.array([190.0, 310.0])
    P_wrong = camera.back_project(uv_wrong, 10.0, K)
    assert assignment2_marks("Q2(2)", uv_undistorted_px=uv_wrong) == 0
    assert assignment2_marks("Q2(3)", K=K, P_cam_m=P_wrong, uv_undistorted_px=uv_wrong) == 10
    v = check_assignment2("Q2(3)", K=K, P_cam_m=P_wrong, uv_undistorted_px=uv_wrong, quiet=True)
    assert "follow-through" in v.message and "your Q2(2) answer" in v.message
    assert assignment2_marks("Q2(4)", P_new_m=R @ P_wrong + t, P_cam_m=P_wrong) == 7
    # but not a point consistent with nothing the student wrote
    assert assignment2_marks("Q2(3)", K=K, P_cam_m=P_wrong, uv_undistorted_px=EXACT) == 4
    # a transposed K costs its 4 marks, and the point computed with it still follows through
    P_Kt = 10.0 * np.linalg.solve(K, np.append(EXACT, 1.0))
    assert assignment2_marks("Q2(3)", K=K.T, P_cam_m=P_Kt, uv_undistorted_px=EXACT) == 6


class Weird:
    def __float__(self):
        raise RuntimeError("boom")


@pytest.mark.parametrize("value", [None, ..., "0.023", Weird(), {"a": 1}, [[1, 2], [3]], np.nan, [], 1e308])
@pytest.mark.parametrize("part", PARTS)
def test_odd_answers_never_raise_nor_write_stderr(part, value, capsys):
    answers = dict.fromkeys(RIGHT, value)
    v = check_assignment2(part, **answers)
    assert assignment2_marks(part, **answers) == 0
    out = capsys.readouterr()
    assert out.err == "" and out.out.count("✗") >= 1 and not v.ok


def test_check_messages_state_the_marks(capsys):
    check_assignment2("Q1(1)", Z_m=0.023)
    assert capsys.readouterr().out.startswith("[10 of 10 marks]\n✓ Q1(1)")
    with pytest.raises(ValueError, match="part must be one of"):
        check_assignment2("Q3(1)", Z_m=1.0)
