"""Notebook 15's "check yourself" questions: the ideas of the camera model, not Assignment 2's sums.

Each question is checked by :func:`check_yourself` with ``course_lib.checks``: a verdict and a hint
that names the idea, never the answer.
"""
from __future__ import annotations

from typing import Any

from .checks import Verdict, check_choice, check_value

__all__ = ["QUESTIONS", "check_yourself"]

QUESTIONS = {
    1: "the factor by which the depth error grows when the depth doubles (same disparity error)",
    2: "how many pixels the radial-tangential model moves a point at the principal point",
    3: "which way calibrated distortion coefficients map: 'a' ideal -> distorted, 'b' distorted -> ideal",
    4: "what turns a pixel into a ray direction: 'a' fu, fv only, 'b' du, dv only, 'c' fu, fv, du and dv",
}


def check_yourself(question: int, answer: Any, quiet: bool = False) -> Verdict:
    """Check the answer to notebook 15's check-yourself `question` (1 to 4)."""
    if question == 1:
        return check_value("depth-error factor", answer, 2.0 ** 2, rtol=1e-9, quiet=quiet,
                           mistakes=[(2.0, "the error grows with Z^2, not with Z: differentiate Z = f b / d."),
                                     (0.5, "a far point has a smaller disparity, so a larger depth error."),
                                     (0.25, "a far point has a smaller disparity, so a larger depth error.")],
                           hint="dZ/dd = -Z^2 / (f b): what does doubling Z do to it?")
    if question == 2:
        return check_value("shift at the principal point", answer, 0.0, atol=1e-9, unit="px", quiet=quiet,
                           hint="at the principal point x = y = 0, so r = 0: evaluate every term of the model there.")
    if question == 3:
        return check_choice("direction of the model", answer, "a", accept=("ideal -> distorted",), quiet=quiet,
                            explanations={"b": "that is the correction reading; section 4 says what calibration "
                                               "tools estimate."})
    if question == 4:
        return check_choice("pixel to ray", answer, "c", quiet=quiet,
                            explanations={"a": "the principal point must be subtracted first.",
                                          "b": "the focal lengths scale the offsets into normalized coordinates."})
    raise ValueError(f"question must be 1, 2, 3 or 4, got {question!r}")
