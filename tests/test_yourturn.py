"""course_lib.yourturn: every exercise's checks teach without giving the answer away.

For each of the exercises: the model answer passes its own check (a "write a function" exercise
with the notebook's own model solution), the placeholder says "not answered yet" with the first
rung of the hint ladder (the idea, never a formula), every listed mistake gets its own hint, and
no message (unanswered, both hint rungs, at least five wrong answers) shows the expected value in
any copyable form (:func:`course_lib.checks.find_values`, the scanner the edition test uses too).
The public face of an exercise gives no way to the expected value."""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import numpy as np
import pytest

from course_lib import checks, gnss, kalman, lsq, robust, yourturn
from course_lib.yourturn import core

ROOT = Path(__file__).resolve().parent.parent
EXERCISES = core.load_all()
SPECS = core._SPECS


def _norm(s: str) -> str:
    return " ".join(str(s).lower().replace("-", " ").replace("_", " ").split())


def notebook_functions() -> dict[str, object]:
    """The model solutions of the "write a function" exercises, defined from the notebooks' own
    solution cells (the check line left out)."""
    found = {}
    for path in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        for cell in json.loads(path.read_text(encoding="utf-8"))["cells"]:
            src = "".join(cell["source"])
            keys = re.findall(r"yourturn\.check\(\s*[\"']([0-9]{2}\.\w+)[\"']", src)
            if "solution" not in cell.get("metadata", {}).get("tags", []) or "def " not in src or not keys:
                continue
            lines = src.splitlines()
            keep = [n for n in ast.parse(src).body if "yourturn" not in ast.get_source_segment(src, n)]
            code = "\n".join("\n".join(lines[n.lineno - 1:n.end_lineno]) for n in keep)   # the check left out
            ns = {"np": np, "gnss": gnss}
            exec(compile(code, f"{path.name} solution of {keys[0]}", "exec"), ns)
            fns = [v for k, v in ns.items() if callable(v) and getattr(v, "__module__", None) is None
                   and k not in ("np", "gnss")]
            found[keys[0]] = fns[0]
    return found


SOLUTIONS = notebook_functions()


def _other_word(expected) -> str:
    return "none of these" if _norm(expected) != "none of these" else "something else"


def wrong_answers(spec: core._Spec, expected, ctx) -> list:
    """At least five wrong answers: the exercise's own mistakes and generic slips."""
    listed = [w for w, _ in spec.mistakes(expected, **ctx) if spec.kind != "numeric" or not callable(w)]
    if spec.kind == "choice":
        return listed + [_other_word(expected), "42", "yes", 3]
    if spec.kind == "function":
        return listed + [lambda *a: 0.0, lambda *a: 1e6, lambda *a: np.nan, lambda *a: "text",
                         lambda *a: 1 / 0]
    e = np.asarray(expected, dtype=float)
    generic = [e * 1000, -e + (e == 0), e * 2 + (e == 0), e * 0.7 + (e == 0), e * 180 / np.pi + 1e-3,
               np.zeros_like(e) + 0.5 * (e == 0) - 1e-7, e + 1.0, e * 1.3 + 1e-3]
    if e.ndim == 2:
        generic.append(e.T + (e.T == e) * 0.5)
    return listed + [g if e.ndim else float(g) for g in generic]


def problems_of(spec: core._Spec, right_answer=None) -> list[str]:
    """Everything wrong with one exercise's checks (an empty list for a good exercise)."""
    found = []
    ctx = spec.example()
    expected = spec.solve(**ctx)
    secret = spec.secret(expected, **ctx) if spec.secret else expected
    right = core._check(spec, expected if right_answer is None else right_answer, True, ctx)
    if not right.ok:
        found.append(f"the model solution fails its own check: {right.message}")
    todo = core._check(spec, ..., True, ctx)
    if todo.ok or todo.answered or checks.NOT_ANSWERED not in todo.message or spec.idea not in todo.message:
        found.append(f"the placeholder does not give 'not answered yet' with the first hint: {todo.message}")
    if "=" in spec.idea:
        found.append(f"the first hint holds an equation (it should give the idea, not the formula): {spec.idea}")
    mistakes = [(w, h) for w, h in spec.mistakes(expected, **ctx) if spec.kind != "numeric" or not callable(w)]
    if len(mistakes) < 3:
        found.append(f"{len(mistakes)} mistakes to feed (values, choices or functions), at least 3 needed")
    messages = [(todo.message, None), (core._hint_text(spec, 1), None), (core._hint_text(spec, 2), None)]
    for wrong, hint in mistakes:
        v = core._check(spec, wrong, True, ctx)
        if v.ok:
            found.append(f"the mistake {wrong!r} passes as right")
        elif hint not in v.message:
            found.append(f"the mistake {wrong!r} does not get its hint {hint!r}: {v.message}")
    wrongs = wrong_answers(spec, expected, ctx)
    if len(wrongs) < 5:
        found.append(f"only {len(wrongs)} wrong answers to feed, at least 5 needed")
    for wrong in wrongs:
        v = core._check(spec, wrong, True, ctx)
        if v.ok:
            found.append(f"the wrong answer {wrong!r} passes as right")
        messages.append((v.message, None if callable(wrong) or spec.kind == "choice" else wrong))
    for m, given in messages:
        shown = checks.find_values(m, secret, given=given) if secret is not None else []
        if shown:
            found.append(f"a message shows the expected value ({shown}): {m}")
        if spec.kind == "choice" and m is not todo.message:
            for a in (expected, *spec.accept):
                tail = m.split(":", 1)[1].split("is not the answer")[-1] if "is not the answer" in m else ""
                if _norm(a) in _norm(tail):
                    found.append(f"a wrong choice's message names the right one: {m}")
    return found


def test_there_are_55_exercises_and_every_function_exercise_has_its_notebook_solution():
    assert len(EXERCISES) == 55
    assert sorted(SOLUTIONS) == sorted(k for k, s in SPECS.items() if s.kind == "function")


@pytest.mark.parametrize("key", sorted(EXERCISES))
def test_exercise_checks_teach_without_giving_the_answer(key):
    assert problems_of(SPECS[key], SOLUTIONS.get(key)) == []


# --- no public way to the expected value ---------------------------------------------------------

PUBLIC_EXERCISE = {"check", "example", "hint", "key", "kind", "notebook", "title"}


def test_yourturn_exposes_checks_and_hints_only():
    assert set(yourturn.__all__) == {"Exercise", "case", "check", "example", "get", "hint"}
    public = {n for n in dir(yourturn) if not n.startswith("_")}
    assert not public & {"solve", "REGISTRY", "load_all", "numeric", "choice", "function", "expected"}


def _values_reachable(obj, ctx) -> list:
    """What the public attributes of an exercise give: plain values, and the results of calling its
    public methods the way a student could (with the example's context)."""
    out = []
    for name in dir(obj):
        attr = getattr(obj, name)
        if name == "check":
            continue  # its Verdict is tested for leaks above
        if callable(attr):
            for args in ((), (1,), (2,)):
                try:
                    out.append(attr(*args, quiet=True) if name == "hint" else attr(*args))
                except TypeError:
                    continue
        else:
            out.append(attr)
    return out


@pytest.mark.parametrize("key", sorted(EXERCISES))
def test_an_exercise_object_gives_no_way_to_the_expected_value(key):
    ex = yourturn.get(key)
    assert set(dir(ex)) == PUBLIC_EXERCISE
    assert not hasattr(ex, "__dict__") and not hasattr(ex, "solve") and not hasattr(ex, "secrets")
    with pytest.raises(AttributeError):
        ex.key = "other"
    spec = SPECS[key]
    ctx = spec.example()
    expected = spec.solve(**ctx)
    secret = spec.secret(expected, **ctx) if spec.secret else expected
    texts = [str(v) for v in _values_reachable(ex, ctx) if not isinstance(v, dict)]
    texts += [type(ex).__doc__ or "", (type(ex).check.__doc__ or ""), repr(ex)]
    if secret is not None:
        for t in texts:
            assert not checks.find_values(t, secret), t
    else:  # a choice: the right word is in no public text
        for t in texts:
            assert _norm(expected) not in _norm(t) or _norm(expected) in _norm(spec.title), t


# --- "write a function": the library function is refused, a failing case can be reproduced ---------

def _kf_with_library(x, P, z, R):
    f = kalman.KalmanFilter([x], [[P]], H=[[1.0]], R=[[R]])
    f.update([z])
    return f.x[0], f.P[0, 0]


LIBRARY_ANSWERS = {
    "02.my_wls": [lsq.solve, lambda H, z, sigma: lsq.solve(H, z, Sigma=np.asarray(sigma) ** 2).x],
    "07.huber_weight": [lambda u, k: robust.Huber(k).weight(u), lambda u, k: robust.Huber(k).psi(u) / u],
    "08.jacobian_row": [lambda p, s: np.r_[gnss.pseudorange(np.atleast_2d(p), np.zeros(1), np.atleast_2d(s))[1][0],
                                           1.0]],
    "09.kf_update_1d": [_kf_with_library],
    "12.pr_residual": [lambda p, b, s, rho, sig: float(
        (gnss.pseudorange(np.atleast_2d(p), np.array([b]), np.atleast_2d(s))[0][0] - rho) / sig)],
}


@pytest.mark.parametrize("key", sorted(LIBRARY_ANSWERS))
def test_a_function_exercise_refuses_the_library_function_it_is_compared_with(key):
    spec = SPECS[key]
    for handed_in in LIBRARY_ANSWERS[key]:
        v = yourturn.check(key, handed_in, quiet=True)
        assert not v.ok and v.score == 0.0 and "the library function this exercise asks you to write" in v.message
    assert yourturn.check(key, SOLUTIONS[key], quiet=True).ok
    if spec.solve() is not None and key != "08.jacobian_row":  # the reference itself calls the library
        assert not yourturn.check(key, spec.solve(), quiet=True).ok


def test_a_failing_case_can_be_reproduced():
    def wrong_wls(H, z, sigma):
        return np.linalg.lstsq(H, z, rcond=None)[0]
    v = yourturn.check("02.my_wls", wrong_wls, quiet=True)
    m = re.search(r'yourturn\.case\("02\.my_wls", (\d+)\)', v.message)
    assert not v.ok and m, v.message
    args = yourturn.case("02.my_wls", int(m.group(1)))
    assert len(args) == 3 and np.asarray(args[0]).ndim == 2
    v = yourturn.check("09.kf_update_1d", lambda x, P, z, R: (x, P), quiet=True)
    case = re.search(r"kf_update_1d\(([^)]*)\)", v.message).group(1)
    assert [float(a) for a in case.split(",")] == list(yourturn.case("09.kf_update_1d", 0))
    with pytest.raises(ValueError, match="not a 'write a function'"):
        yourturn.case("05.gn_step", 0)


# --- the hint ladder and the fixes of single exercises --------------------------------------------

def test_the_second_rung_is_reached_by_hint_and_after_an_unexplained_wrong_answer(capsys):
    text = yourturn.hint("09.kf_gain")
    assert "hint 2 of 2" in text and "__" in text and capsys.readouterr().out.strip() == text
    ctx = yourturn.example("09.kf_gain")
    v = yourturn.check("09.kf_gain", np.array([[0.3], [0.1]]), quiet=True, **ctx)
    assert not v.ok and SPECS["09.kf_gain"].gap in v.message
    todo = yourturn.check("09.kf_gain", ..., quiet=True, **ctx)
    assert 'yourturn.hint("09.kf_gain")' in todo.message
    with pytest.raises(ValueError, match="hint level"):
        yourturn.hint("09.kf_gain", 3)


def test_kf_gain_checks_the_shape():
    ctx = yourturn.example("09.kf_gain")
    K = core._expected("09.kf_gain", **ctx)
    assert K.shape == (2, 1) and yourturn.check("09.kf_gain", K, quiet=True, **ctx).ok
    v = yourturn.check("09.kf_gain", K.T, quiet=True, **ctx)
    assert not v.ok and "shape (2, 1)" in v.message and "transpose" in v.message


def test_a_factor_of_two_is_diagnosed_only_where_a_half_can_be_the_slip():
    ctx = yourturn.example("09.q_pp")
    assert ctx["q"] == 0.5
    e = core._expected("09.q_pp", **ctx)
    assert "2 times too large" in yourturn.check("09.q_pp", 2 * e, quiet=True, **ctx).message
    ctx = yourturn.example("01.posterior_sigma")
    e = core._expected("01.posterior_sigma", **ctx)
    assert "2 times" not in yourturn.check("01.posterior_sigma", 2 * e, quiet=True, **ctx).message


def test_allan_arw_read_in_the_plot_unit_gets_a_hint():
    ctx = yourturn.example("10.allan_arw")
    e = core._expected("10.allan_arw", **ctx)
    assert "deg/h" in yourturn.check("10.allan_arw", e * 180 / np.pi * 3600, quiet=True, **ctx).message


@pytest.mark.parametrize("key,answer", [("05.exact_when", "linear residuals"), ("05.exact_when", "zero residuals"),
                                        ("12.jtj_structure", "block tri-diagonal"),
                                        ("12.jtj_structure", "Block-Tridiagonal")])
def test_equivalent_right_answers_are_accepted(key, answer):
    assert yourturn.check(key, answer, quiet=True).ok


def test_the_sagnac_exercise_wants_the_full_model_and_names_a_sagnac_sized_miss():
    ctx = yourturn.example("08.neg_log_likelihood")
    full = core._expected("08.neg_log_likelihood", **ctx)
    p = np.asarray(ctx["pos_rx_ecef_m"], dtype=float)
    rng_m = np.linalg.norm(ctx["pos_sv_ecef_m"] - p, axis=1)
    r = rng_m + ctx["clock_bias_m"] - ctx["pr_m"]
    s = ctx["sigma_pr_m"]
    no_sagnac = float(np.sum(r ** 2 / (2 * s ** 2) + np.log(np.sqrt(2 * np.pi) * s)))
    assert abs(no_sagnac - full) > 1.0  # the Sagnac term matters here
    assert yourturn.check("08.neg_log_likelihood", full, quiet=True, **ctx).ok
    v = yourturn.check("08.neg_log_likelihood", no_sagnac, quiet=True, **ctx)
    assert "Sagnac" in v.message and "rounded" not in v.message
    # a Sagnac-sized miss that matches no listed mistake is not called rounding either
    v = yourturn.check("08.neg_log_likelihood", full * 1.004, quiet=True, **ctx)
    assert not v.ok and "rounded" not in v.message


def test_checks_and_yourturn_word_a_unit_slip_the_same_way():
    ctx = yourturn.example("15.depth_resolution")
    e = core._expected("15.depth_resolution", **ctx)
    v = yourturn.check("15.depth_resolution", e * 1000, quiet=True, **ctx)
    assert checks.scale_hint(3, "m") in v.message
    assert checks.scale_hint(3, "m") in checks.check_value("Z", 23.0, 0.023, unit="m", quiet=True).message


# --- the checks above can fail: planted bad exercises are caught ------------------------------------

def _planted(**overrides):
    base = dict(key="99.planted", title="planted", kind="numeric", solve=lambda: 0.023, example=dict,
                idea="Depth from disparity, derived in section 1.", gap="Z = f b / __.",
                mistakes=lambda e: [(23.0, "baseline in mm?"), (-0.023, "sign"), (0.23, "a factor 10")])
    base.update(overrides)

    def judge(given, expected, context, quiet):
        return checks.check_value("planted", given, expected, unit="m", mistakes=base["mistakes"](expected),
                                  quiet=quiet)

    return core._Spec(base["key"], base["title"], base["kind"], base["solve"], base.get("judge", judge),
                      base["mistakes"], base["example"], base["idea"], base["gap"])


def test_a_good_planted_exercise_has_no_problems():
    assert problems_of(_planted()) == []


@pytest.mark.parametrize("override,fragment", [
    (dict(mistakes=lambda e: [(23.0, "baseline in mm?")]), "at least 3"),
    (dict(mistakes=lambda e: [(23.0, "the answer is 0.023 m"), (-0.023, "s"), (0.23, "f")]), "shows the expected"),
    (dict(mistakes=lambda e: [(0.023, "x"), (-0.023, "s"), (0.23, "f")]), "passes as right"),
    (dict(judge=lambda g, e, c, q: checks.emit(False, f"planted: expected {e:.3f} m", True)), "fails its own"),
    (dict(idea="Z = f b / d."), "holds an equation"),
    (dict(gap="Z = f b / d = 0.023 m"), "shows the expected"),
])
def test_planted_bad_exercises_are_caught(override, fragment):
    assert any(fragment in p for p in problems_of(_planted(**override)))


def test_builders_register_checkable_exercises():
    try:
        core.numeric("98.depth", "depth Z", unit="m", solve=lambda f_px, b_m, d_px: f_px * b_m / d_px,
                     idea="Depth from disparity.", gap="Z = f b / __, b in metres.",
                     mistakes=lambda e, **c: [(e * 1000, "b in mm?"), (-e, "d = u_l - u_r"), (e / 3, "x3")],
                     example=lambda: dict(f_px=460.0, b_m=0.01, d_px=200.0))
        assert problems_of(SPECS["98.depth"]) == []
        core.choice("98.kernel", "a convex kernel", answer="huber", accept=("l1",), idea="convex?", gap="psi __",
                    explanations={"cauchy": "redescending", "geman mcclure": "redescending", "l0": "no"})
        assert problems_of(SPECS["98.kernel"]) == [] and yourturn.check("98.kernel", "L1", quiet=True).ok
        core.function("98.weight", "Huber weight", reference=lambda u: min(1.0, 1.345 / abs(u)),
                      cases=lambda: [(0.5,), (3.0,), (-4.0,)], idea="flat, then falling", gap="w = min(1, __)",
                      mistakes=[(lambda u: 1.0, "that is L2"), (lambda u: 1.345 / abs(u), "min(1, ...)"),
                                (lambda u: min(1.0, 1.345 / u), "|u|")])
        assert problems_of(SPECS["98.weight"], lambda u: min(1.0, 1.345 / abs(u))) == []
        with pytest.raises(ValueError, match="twice"):
            core.numeric("98.depth", "again", solve=lambda: 1, idea="i", gap="g", mistakes=lambda e: [])
        with pytest.raises(ValueError, match="both rungs"):
            core.numeric("98.nohint", "no hint", solve=lambda: 1, idea="", gap="g", mistakes=lambda e: [])
    finally:
        for k in ("98.depth", "98.kernel", "98.weight", "98.nohint"):
            core._unregister(k)
