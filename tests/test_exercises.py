"""The "Your turn" exercises: every model solution passes its own check, the placeholder says "not
answered yet", every listed mistake gets its own hint, and no message shows the expected value.
Every lecture notebook from 01 on has at least two exercises stored unanswered, each followed by
its model solution in a collapsed cell."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from course_lib import checks, yourturn
from course_lib.yourturn import core

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
EXERCISES = yourturn.load_all()


def _norm(s: str) -> str:
    return " ".join(str(s).lower().replace("-", " ").replace("_", " ").split())


def problems_of(ex: core.Exercise) -> list[str]:
    """Everything wrong with one exercise's checks (an empty list for a good exercise)."""
    found = []
    ctx = ex.example()
    expected = ex.solve(**ctx)
    secret = ex.secrets(**ctx)
    right = ex.check(expected, quiet=True, **ctx)
    if not right.ok:
        found.append(f"the model solution fails its own check: {right.message}")
    todo = ex.check(..., quiet=True, **ctx)
    if todo.ok or todo.answered or checks.NOT_ANSWERED not in todo.message or ex.first_hint not in todo.message:
        found.append(f"the placeholder does not give 'not answered yet' with the first hint: {todo.message}")
    mistakes = [(w, h) for w, h in ex.mistakes(expected, **ctx) if ex.kind != "numeric" or not callable(w)]
    if len(mistakes) < 3:
        found.append(f"{len(mistakes)} mistakes to feed (values, choices or functions), at least 3 needed")
    messages = [(todo.message, None)]
    for wrong, hint in mistakes:
        v = ex.check(wrong, quiet=True, **ctx)
        messages.append((v.message, None if callable(wrong) or ex.kind == "choice" else wrong))
        if v.ok:
            found.append(f"the mistake {wrong!r} passes as right")
        elif hint not in v.message:
            found.append(f"the mistake {wrong!r} does not get its hint {hint!r}: {v.message}")
    for m, given in messages:
        if secret is not None and checks.leaks(m, secret, given):
            found.append(f"a message shows the expected value: {m}")
        if ex.kind == "choice" and m is not todo.message:
            for a in (expected, *ex.notes.get("accept", ())):
                if _norm(a) in _norm(m.split(":", 1)[1].split("is not the answer")[-1]):
                    found.append(f"a wrong choice's message names the right one: {m}")
    return found


@pytest.mark.parametrize("key", sorted(EXERCISES))
def test_exercise_checks_teach_without_giving_the_answer(key):
    assert problems_of(EXERCISES[key]) == []


def _outputs_text(cell) -> str:
    parts = []
    for out in cell.get("outputs", []):
        if "text" in out:
            parts.append("".join(out["text"]) if isinstance(out["text"], list) else out["text"])
        for v in out.get("data", {}).values():
            if isinstance(v, (str, list)):
                parts.append("".join(v) if isinstance(v, list) else v)
    return "".join(parts)


def _keys_in(source: str) -> list[str]:
    import re

    return re.findall(r"yourturn\.check\(\s*[\"']([0-9]{2}\.[A-Za-z0-9_]+)[\"']", source)


def exercise_cells(nb: dict) -> list[tuple[str, str]]:
    """(key, problem) for every exercise cell of a notebook; problem is "" for a well-formed one."""
    cells = nb["cells"]
    found = []
    for i, cell in enumerate(cells):
        if cell["cell_type"] != "code" or cell.get("metadata", {}).get("jupyter", {}).get("source_hidden"):
            continue
        src = "".join(cell["source"])
        for key in _keys_in(src):
            problem = ""
            if "..." not in src:
                problem = "the answer does not start as ..."
            elif checks.NOT_ANSWERED not in _outputs_text(cell):
                problem = "the stored output is not 'not answered yet'"
            else:
                nxt = cells[i + 1] if i + 1 < len(cells) else None
                if nxt is None or not nxt.get("metadata", {}).get("jupyter", {}).get("source_hidden"):
                    problem = "no collapsed model-solution cell right after it"
                elif key not in _keys_in("".join(nxt["source"])):  # it asserts the check quietly: no output
                    problem = "the collapsed solution cell does not check the same key"
            found.append((key, problem))
    return found


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.name[:2] != "00"], ids=lambda p: p.name)
def test_notebook_has_exercises_stored_unanswered(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    cells = exercise_cells(nb)
    bad = [(k, p) for k, p in cells if p]
    assert not bad, f"{path.name}: {bad}"
    good = {k for k, _ in cells}
    assert len(good) >= 2, f"{path.name} has {len(good)} 'Your turn' exercise(s), at least 2 expected"
    unknown = sorted(k for k in good if k not in EXERCISES)
    assert not unknown, f"{path.name} checks unregistered exercises {unknown}"
    number = path.name[:2]
    unused = sorted(k for k in EXERCISES if k.startswith(number + ".") and k not in good)
    assert not unused, f"exercises {unused} are registered but not in {path.name}"


# --- the checks above can fail: planted bad exercises are caught ------------------------------------

def _planted(**overrides):
    base = dict(key="99.planted", title="planted", kind="numeric", solve=lambda: 0.023,
                example=dict, first_hint="Z = f b / d.",
                mistakes=lambda e: [(23.0, "baseline in mm?"), (-0.023, "sign"), (0.23, "a factor 10")])
    base.update(overrides)

    def judge(given, expected, context, quiet):
        return checks.check_value("planted", given, expected, unit="m", mistakes=base["mistakes"](expected),
                                  quiet=quiet)

    return core.Exercise(base["key"], base["title"], base["kind"], base["solve"], base.get("judge", judge),
                         base["mistakes"], base["example"], base["first_hint"])


def test_a_good_planted_exercise_has_no_problems():
    assert problems_of(_planted()) == []


@pytest.mark.parametrize("override,fragment", [
    (dict(mistakes=lambda e: [(23.0, "baseline in mm?")]), "at least 3"),
    (dict(mistakes=lambda e: [(23.0, "the answer is 0.023 m"), (-0.023, "s"), (0.23, "f")]), "shows the expected"),
    (dict(mistakes=lambda e: [(0.023, "x"), (-0.023, "s"), (0.23, "f")]), "passes as right"),
    (dict(judge=lambda g, e, c, q: checks.emit(False, f"planted: expected {e:.3f} m", True)), "fails its own"),
])
def test_planted_bad_exercises_are_caught(override, fragment):
    assert any(fragment in p for p in problems_of(_planted(**override)))


def test_leak_detector_sees_every_common_rendering():
    for shown in ("0.023", "0.0230", "2.3e-02", "2.30e-02", "[0.023, 1]", "0.02300"):
        assert checks.leaks(f"you should have {shown} m", 0.023), shown
    assert not checks.leaks("you gave 10.023 m; 1 of 3 checks pass", 0.023)
    assert checks.leaks("K = [[264.9, 0, 334.39]]", np.array([[264.9, 0.0, 334.39]]))


def test_builders_register_checkable_exercises():
    try:
        ex = yourturn.numeric("98.depth", "depth Z", unit="m", solve=lambda f_px, b_m, d_px: f_px * b_m / d_px,
                              first_hint="Z = f b / d, with b in metres.",
                              mistakes=lambda e, **c: [(e * 1000, "b in mm?"), (-e, "d = u_l - u_r"), (e / 2, "x2")],
                              example=lambda: dict(f_px=460.0, b_m=0.01, d_px=200.0))
        assert problems_of(ex) == []
        ch = yourturn.choice("98.kernel", "a convex kernel", answer="huber", accept=("l1",), first_hint="convex?",
                             explanations={"cauchy": "redescending", "geman mcclure": "redescending", "l0": "no"})
        assert problems_of(ch) == [] and yourturn.check("98.kernel", "L1", quiet=True).ok
        fn = yourturn.function("98.weight", "Huber weight", reference=lambda u: min(1.0, 1.345 / abs(u)),
                               cases=lambda: [(0.5,), (3.0,), (-4.0,)], first_hint="w = min(1, k/|u|)",
                               mistakes=[(lambda u: 1.0, "that is L2"), (lambda u: 1.345 / abs(u), "min(1, ...)"),
                                         (lambda u: min(1.0, 1.345 / u), "|u|")])
        assert problems_of(fn) == []
        with pytest.raises(ValueError, match="twice"):
            yourturn.numeric("98.depth", "again", solve=lambda: 1, first_hint="", mistakes=lambda e: [])
    finally:
        for k in ("98.depth", "98.kernel", "98.weight"):
            core.REGISTRY.pop(k, None)
