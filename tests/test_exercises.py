"""The "Your turn" exercises in the lecture notebooks: every lecture notebook from 01 on has at least
two exercises stored unanswered, each followed by its model solution in a collapsed cell tagged
`solution` (the tag is what the student edition removes), and every registered exercise is in its
notebook. The checks themselves are tested in tests/test_yourturn.py."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from course_lib import checks, yourturn
from course_lib.yourturn import core

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
EXERCISES = core.load_all()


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
                elif "solution" not in nxt.get("metadata", {}).get("tags", []):
                    problem = "the model-solution cell is not tagged 'solution'"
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
    assert sorted(good) == registered_of(path.name[:2]), f"exercises registered but not in {path.name}"


def registered_of(number: str) -> list[str]:
    return sorted(k for k in EXERCISES if k.startswith(number + "."))


def test_every_solution_cell_is_a_tagged_exercise_solution():
    """Only model solutions carry the tag (the edition removes exactly these cells)."""
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        for i, cell in enumerate(cells):
            if "solution" in cell.get("metadata", {}).get("tags", []):
                assert cell["cell_type"] == "code" and i > 0 and _keys_in("".join(cell["source"])), path.name
                assert _keys_in("".join(cell["source"])) == _keys_in("".join(cells[i - 1]["source"])), path.name


def test_the_placeholder_is_not_answered_yet_for_every_exercise():
    for number in [p.name[:2] for p in NOTEBOOKS if p.name[:2] != "00"]:
        for key in registered_of(number):
            v = yourturn.check(key, ..., quiet=True)
            assert not v.ok and not v.answered and checks.NOT_ANSWERED in v.message and "yourturn.hint" in v.message



