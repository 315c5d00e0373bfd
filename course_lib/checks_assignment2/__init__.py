"""The student's checks of Assignment 2: is the answer readable? (side wing)

A check cell of ``exercises/assignment2`` calls :func:`check_assignment2`. It says whether each answer
can be marked: a number or an array of the shape asked for, finite, in the unit of its name, and in a
range so wide that it pins nothing (a depth between 0.1 mm and 10 km). It never says whether the
answer is right, and it gives the same message for every readable answer, right or wrong: whether it
is right, and what mistake it shows, comes in the feedback after grading. The answer key is not part
of ``course_lib``; it lives with the instructor's grading tools.

    >>> v = check_assignment2("Q1(1)", Z_m=0.5, quiet=True)
    >>> v.message
    '✓ Q1(1) Z_m: readable (one number in metres, finite). Whether it is right is marked after grading.'

The hidden part of each check cell (in the instructor's version only) records the answer variables for
the grader with :func:`record_answers` (``course_lib.checks_assignment2.record``).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..checks import Verdict, emit, not_answered
from .record import PART_ANSWERS, Missing, Unreadable, read_recorded_answers, record_answers

__all__ = ["PARTS", "AUTO_PARTS", "MARKS", "PART_ANSWERS", "FORM", "check_assignment2", "check_answer_form",
           "record_answers", "read_recorded_answers", "Missing", "Unreadable"]

MARKS = {"Q1(1)": 10, "Q1(2)": 5, "Q1(3)": 5, "Q2(1)": 3, "Q2(2)": 10, "Q2(3)": 10, "Q2(4)": 7}
"""Marks per part (50 in all); Q1(3) and Q2(1) are written answers, marked by hand."""
PARTS = tuple(MARKS)
AUTO_PARTS = tuple(PART_ANSWERS)
"""The parts marked automatically, by the grader, from the recorded answer variables."""

UNIT_WORDS = {"m": "metres", "px": "pixels"}
FORM = {
    # name: (shape, unit, largest magnitude an entry may have, smallest positive value or None)
    "Z_m": ((), "m", 1e4, 1e-4),
    "Z_max_m": ((), "m", 1e4, 1e-4),
    "uv_undistorted_px": ((2,), "px", 1e5, None),
    "K": ((3, 3), "px", 1e5, None),
    "P_cam_m": ((3,), "m", 1e5, None),
    "P_new_m": ((3,), "m", 1e5, None),
}
"""What a readable answer is: shape, unit and a range wide enough to pin no value."""


def _what(shape: tuple, unit: str) -> str:
    n = int(np.prod(shape))
    words = UNIT_WORDS.get(unit, unit)
    if n == 1:
        return f"one number in {words}"
    if len(shape) == 2:
        return f"a {shape[0]} x {shape[1]} array"
    return f"{n} numbers in {words}"


def check_answer_form(part: str, name: str, given: Any, quiet: bool = True) -> Verdict:
    """Whether the answer variable `name` of `part` is readable (shape, finite, unit, wide range)."""
    shape, unit, biggest, smallest = FORM[name]
    label = f"{part} {name}"
    if given is Ellipsis:
        return not_answered(label, "", quiet)
    if isinstance(given, Missing):
        return emit(False, f"{label}: `{name}` is not defined (was its answer cell run?).", quiet, 0.0)
    if given is None:
        return emit(False, f"{label}: the answer is None: did you assign your result to `{name}`?", quiet, 0.0)
    if isinstance(given, (str, bytes)):
        return emit(False, f"{label}: the answer is a text; give a number (without quotes).", quiet, 0.0)
    try:
        arr = np.asarray(given, dtype=float)
    except (TypeError, ValueError):
        return emit(False, f"{label}: the answer is a {type(given).__name__}, not a number or an array.", quiet, 0.0)
    n = int(np.prod(shape))
    if arr.size != n or (len(shape) == 2 and arr.shape != shape):
        return emit(False, f"{label}: expected {_what(shape, unit)} (shape {shape}), you gave shape {arr.shape}.",
                    quiet, 0.0)
    if not np.all(np.isfinite(arr)):
        return emit(False, f"{label}: the answer contains NaN or inf.", quiet, 0.0)
    words = UNIT_WORDS.get(unit, unit)
    if np.max(np.abs(arr)) > biggest:
        return emit(False, f"{label}: an entry is larger than {biggest:g} {unit}, beyond anything this question "
                           f"can give: is it in {words}?", quiet, 0.0)
    if smallest is not None and not float(arr.reshape(-1)[0]) >= smallest:
        return emit(False, f"{label}: a depth is a positive length of at least {smallest:g} {unit} (in {words}).",
                    quiet, 0.0)
    return emit(True, f"{label}: readable ({_what(shape, unit)}, finite). Whether it is right is marked after "
                      "grading.", quiet)


def check_assignment2(part: str, *, accept: str = "", quiet: bool = False, **answers) -> Verdict:
    """Whether the answers of `part` ("Q1(1)", "Q1(2)", "Q2(2)", "Q2(3)", "Q2(4)") can be marked.

    Pass the answer variables by their names (`Z_m=Z_m`). The message says, for each, whether it is
    readable; it is the same for every readable answer, right or wrong. `accept` is the course's Q2(2)
    convention, shown in the setup cell; the check does not use it. Prints the message (unless `quiet`)
    and returns the Verdict (score 1 when every answer is readable).
    """
    if part not in PART_ANSWERS:
        raise ValueError(f"part must be one of {list(PART_ANSWERS)}, got {part!r}")
    own = PART_ANSWERS[part][: 2 if part == "Q2(3)" else 1]  # the others are earlier parts' answers
    verdicts = [check_answer_form(part, n, answers.get(n, Missing(n))) for n in own]
    ok = all(verdicts)
    v = Verdict(ok, "\n".join(x.message for x in verdicts), 1.0 if ok else 0.0,
                all(x.answered for x in verdicts))
    if not quiet:
        print(v.message)
    return v
