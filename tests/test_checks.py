"""course_lib.checks: verdicts with actionable messages; never raises on a student's answer, never stderr."""
from __future__ import annotations

import numpy as np
import pytest

from course_lib import checks


@pytest.mark.parametrize("given", [0.023, np.float32(0.023), [0.023], (0.023,), np.array([[0.023]]), 23e-3])
def test_accepts_any_numeric_form_of_the_right_answer(given, capsys):
    v = checks.check_value("depth Z", given, 0.023, unit="m", rtol=1e-3)
    assert v.ok and v.score == 1.0
    out = capsys.readouterr()
    assert out.out.startswith("✓ depth Z") and out.err == ""


@pytest.mark.parametrize("given,fragment", [
    (None, "nothing (None)"), ("0.023", "the text"), ([1, 2], "shape"),
    (np.nan, "NaN"), (object(), "not a number"), (23.0, "Hint: baseline in mm?"),
])
def test_wrong_answers_get_a_message_never_an_exception(given, fragment, capsys):
    v = checks.check_value("depth Z", given, 0.023, unit="m", mistakes=[(23.0, "baseline in mm?")])
    assert not v.ok and v.score == 0.0
    out = capsys.readouterr()
    assert fragment in out.out and out.err == ""
    assert out.out.startswith("✗ depth Z")


def test_predicate_mistakes_and_default_hint():
    v = checks.check_value("angle", 90.0, np.pi / 2, unit="rad",
                           mistakes=[(lambda a: np.allclose(np.deg2rad(a), np.pi / 2), "degrees, not radians")],
                           quiet=True)
    assert "degrees, not radians" in v.message
    v = checks.check_value("angle", 3.0, np.pi / 2, hint="draw it", quiet=True)
    assert "Hint: draw it" in v.message


def test_check_function_scores_fraction_and_reports_exceptions(capsys):
    def student(x):
        if x < 0:
            raise ValueError("negative")
        return x * 2
    v = checks.check_function("double", student, [((1.0,), 2.0), ((2.0,), 4.0), ((-1.0,), -2.0), ((3.0,), 7.0)])
    assert not v.ok and v.score == pytest.approx(0.5)
    out = capsys.readouterr()
    assert "2 of 4" in out.out and "raised ValueError: negative" in out.out and out.err == ""
    assert checks.check_function("f", 3, [((1,), 1)], quiet=True).score == 0.0


def test_verdict_is_not_displayed_twice():
    v = checks.check_value("x", 1, 1, quiet=True)
    assert v._ipython_display_() is None and bool(v)
    assert checks.summary([v, checks.check_value("y", 0, 1, quiet=True)], quiet=True).score == 0.5


def test_placeholder_is_not_answered_yet_with_the_first_hint(capsys):
    v = checks.check_value("depth Z", ..., 0.023, unit="m", hint="Z = f b / d")
    assert not v.ok and not v.answered
    out = capsys.readouterr().out
    assert out.startswith("○ depth Z: not answered yet") and "Hint: Z = f b / d" in out


@pytest.mark.parametrize("given,expected,fragment", [
    (23.0, 0.023, "1000 times too large"), (-0.023, 0.023, "sign is wrong"), (0.023, 0.0230456, "rounded too coarsely"),
    (0.02305, 0.0230456, "rounded too coarsely"), (0.02304565, 0.0230456, "rounded too coarsely"),
    ([[1, 0], [2, 1]], [[1, 2], [0, 1]], "transpose"), ([3.0, 2.0, 1.0], [1.0, 2.0, 3.0], "reverse order"),
    ([1.0, 2.0, 3.5], [1.0, 2.0, 3.0], "entry 2 is wrong"), (90.0, np.pi / 2, "degrees where radians"),
    (0.046, 0.023, "2 times too large"),
])
def test_wrong_answers_are_diagnosed_without_the_expected_value(given, expected, fragment):
    unit = "rad" if fragment.startswith("degrees") else ""
    v = checks.check_value("x", given, expected, unit=unit, halves="2 times" in fragment, quiet=True)
    assert not v.ok and fragment in v.message
    assert not checks.leaks(v.message, expected, given)


def test_check_function_names_a_matching_mistake_and_hides_expected_outputs():
    cases = [((2.0,), 0.25), ((4.0,), 1 / 16)]
    v = checks.check_function("w", lambda s: 1 / s, cases, mistakes=[(lambda s: 1 / s, "weights are 1/sigma^2")],
                              quiet=True)
    assert "weights are 1/sigma^2" in v.message and not checks.leaks(v.message, [0.25, 1 / 16])


@pytest.mark.parametrize("given,ok,fragment", [
    ("Block-Tridiagonal", True, "is right"), ("banded", True, "is right"), ("DENSE", False, "fill-in"),
    (["banded"], False, "give one choice"), ({"a"}, False, "give one choice"), (None, False, "nothing"),
])
def test_check_choice_forgives_case_accepts_synonyms_and_explains(given, ok, fragment):
    v = checks.check_choice("structure", given, "banded", accept=("block tridiagonal",),
                            explanations={"Dense": "no fill-in happens between distant epochs"}, quiet=True)
    assert v.ok is ok and fragment in v.message


def test_generic_factor_hints_fire_only_where_their_cause_can_be_the_mistake():
    assert "2 times" not in checks.check_value("Q_pp", 2 * 10.67, 10.67, quiet=True).message
    assert "2 times" in checks.check_value("Q_pp", 2 * 10.67, 10.67, halves=True, quiet=True).message
    assert "degrees" not in checks.check_value("x", 90.0, np.pi / 2, unit="m", quiet=True).message
    assert "degrees" in checks.check_value("x", 90.0, np.pi / 2, unit="rad/s", quiet=True).message
    # a power of ten that is no unit prefix (1e8) is not called a unit mistake
    assert "units" not in checks.check_value("alpha", 1e4, 1e-4, quiet=True).message


def test_one_wording_for_a_power_of_ten():
    v = checks.check_value("depth", 23.0, 0.023, unit="m", quiet=True)
    assert "your answer is 1000 times too large: check the units (millimetres against metres)." in v.message
    assert checks.scale_hint(-3, "m") == "your answer is 1000 times too small: check the units (millimetres against metres)."
    assert "100 times too large" in checks.scale_hint(2, "m") and "centimetres" in checks.scale_hint(2, "m")


def test_shapes_must_mean_the_same():
    col = np.array([[0.25], [0.0625]])
    assert checks.check_value("K", [0.25, 0.0625], col, quiet=True).ok            # a flat vector for a column
    assert checks.check_value("K", [[[0.25], [0.0625]]], col, quiet=True).ok
    v = checks.check_value("K", col.T, col, quiet=True)                              # a row for a column
    assert not v.ok and "shape (2, 1)" in v.message and "transpose" in v.message
    assert not checks.check_value("M", [1.0, 2.0, 3.0, 4.0], np.array([[1.0, 2.0], [3.0, 4.0]]), quiet=True).ok


def _square(x):
    return x * x


def test_check_function_refuses_the_library_function_it_is_compared_with():
    cases = [((3.0,), 9.0), ((-1.5,), 2.25)]
    alias = _square
    for handed_in in (_square, alias, lambda x: _square(x), lambda x: 0 + alias(x)):
        v = checks.check_function("square", handed_in, cases, forbidden=(_square,), quiet=True)
        assert not v.ok and v.score == 0.0 and "_square" in v.message and "write it yourself" in v.message.replace(
            "to write yourself", "write it yourself")
    assert checks.check_function("square", lambda x: x ** 2, cases, forbidden=(_square,), quiet=True).ok
    import sys
    assert sys.getprofile() is None  # the watch is switched off again


def test_a_failing_case_is_printed_in_full_precision():
    x = 0.1 + 0.2  # 0.30000000000000004
    v = checks.check_function("f", lambda a, b: 0.0, [((x, np.array([1 / 3, 2.0])), 1.0)], quiet=True)
    assert "0.30000000000000004" in v.message and "0.3333333333333333" in v.message and "test case 0" in v.message
    big = np.arange(12.0).reshape(3, 4)
    v = checks.check_function("f", lambda a: 0.0, [((big,), 1.0)], case_help='yourturn.case("02.my_wls", i)', quiet=True)
    assert "<array of shape (3, 4)>" in v.message and 'yourturn.case("02.my_wls", 0)' in v.message


@pytest.mark.parametrize("text", ["68.2394", "[68.24, -14.67]", "6.8239e+01", "6.82E1", "x = 68.239412",
                                  "array([ 68.2394 , -14.674 ])", "68.23941234"])
def test_the_scanner_finds_a_value_in_any_copyable_form(text):
    assert checks.find_values(text, [68.23941234, -14.674012])


@pytest.mark.parametrize("text", ["jupyterlab==4.6.7", "168.2394", "-68.2394 is yours", "6.9", "1 of 3 checks"])
def test_the_scanner_does_not_see_other_numbers(text):
    assert not checks.find_values(text, [68.23941234, 4.6], given=[-68.2394])


def test_the_scanner_finds_a_matrix_written_as_a_list():
    K = [[264.9, 0.0, 334.39], [0.0, 264.7, 183.39], [0.0, 0.0, 1.0]]
    for text in ("K = [[264.9, 0, 334.39], [0, 264.7, 183.39], [0, 0, 1]]",
                 "[[264.9    0.   334.39]\n [  0.   264.7  183.39]\n [  0.     0.     1.  ]]"):
        assert checks.find_values(text, [], matrices=[K]), text
    assert not checks.find_values("fu = 264.9 px, fv = 264.7 px, du = 334.39 px", [], matrices=[K])
