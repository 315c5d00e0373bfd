"""The stored outputs of every notebook mean the same on any CPU, and show no practice answer.

1. No number printed at rounding level. BLAS kernels differ by CPU, so a gradient of 3.64e-15 here is
   3.66e-15 there and nbval fails on a notebook nobody broke. A figure that small is rounding for
   every quantity the course prints (its scale is metres, seconds, radians, or a relative measure),
   so it must print as a bound ("< 1e-12", "below 1e-10: True"). Flagged: a number in mantissa-exponent
   form with an exponent of -11 or less, unless it is a bound or a tolerance (a bare power of ten
   after "<", "<=", "below", "to", "within", "reached", "relative +", "tol="), and any number with 13 or more significant
   digits. Exceptions are listed in ALLOWED, each with its reason.
2. A practice exercise's model solution (the collapsed cell after a "Your turn" exercise) stores no
   output and is collapsed in input and output: JupyterLab shows a collapsed cell's stored output, so
   a printed verdict would show the answer under every exercise. The solution asserts its check
   quietly, so nbval still runs it against the check.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from execute_notebook import is_practice_solution  # noqa: E402

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb")) + sorted((ROOT / "solutions").glob("*/*.ipynb"))

# a number in mantissa-exponent form with exponent <= -11, e.g. 3.64e-15, 4e-16, 1.2E-11
TINY = re.compile(r"(?<![\w.])-?(\d(?:\.\d+)?)[eE]-0*(1[1-9]|[2-9]\d|\d{3,})\b")
# a fixed-point or mantissa number with 13 or more significant digits (float repr noise)
LONG = re.compile(r"(?<![\w.])-?\d*\.?\d{13,}(?:[eE][-+]?\d+)?")
# what may stand before a bound or a tolerance: the bare power of ten after it is not a measurement
BOUND_BEFORE = re.compile(r"(<=?|≤|below|under|to|within|reached|relative \+|tol=|gtol=|xtol=|rtol=|atol=)\s*$")

# (notebook stem, exact text) -> reason. Keep it short: each entry is a number that is exact, not
# rounding, however small it looks.
ALLOWED = {
    ("05_gauss_newton", "2.0e-11"):
        "||db|| / ||b|| for db = 1e-8 on b = (500, 2.4e-4): exact arithmetic on the given numbers, the "
        "unscaled test's blind spot the cell demonstrates",
}


def _texts(cell):
    for out in cell.get("outputs", []):
        if "text" in out:
            yield "".join(out["text"])
        for mime in ("text/plain", "text/markdown", "text/html"):
            if mime in out.get("data", {}):
                yield "".join(out["data"][mime])


def rounding_level_numbers(text: str):
    """The numbers in `text` printed at rounding level (module docstring, rule 1)."""
    for m in TINY.finditer(text):
        bare_power = m.group(1) == "1"
        if bare_power and BOUND_BEFORE.search(text[:m.start()]):
            continue
        yield m.group(0)
    for m in LONG.finditer(text):
        yield m.group(0)


def _context(text: str, token: str) -> str:
    i = text.find(token)
    return text[max(0, i - 60): i + len(token) + 20].replace("\n", " | ")


def test_the_scan_catches_rounding_and_spares_bounds():
    caught = list(rounding_level_numbers(
        "||g||_inf = 3.64e-15; 4e-16 m; -1.2E-11; cos 2.5e-08; x = 0.30000000000000004; t = 1e-12 s"))
    assert caught == ["3.64e-15", "4e-16", "-1.2E-11", "1e-12", "0.30000000000000004"]
    spared = list(rounding_level_numbers(
        "below 1e-12: True; < 1e-12; <= 1e-15; (to 1e-12); gtol=1e-14; within 1e-09 relative + 1e-12 rad/s; "
        "x = 25.279 m; 6375087.588 m; 2.5e-08"))
    assert spared == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_no_number_printed_at_rounding_level(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    found = []
    code_index = -1
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        code_index += 1
        for text in _texts(cell):
            for token in rounding_level_numbers(text):
                if (path.stem, token) in ALLOWED:
                    continue
                found.append(f"code cell {code_index}: {token!r} in '...{_context(text, token)}...'")
    assert not found, (f"{path.name} prints numbers at rounding level (they differ from CPU to CPU; print a "
                       "bound such as '< 1e-12', or round to what the tolerance resolves):\n  " + "\n  ".join(found))


def test_allowed_entries_are_still_needed():
    seen = set()
    for path in NOTEBOOKS:
        nb = json.loads(path.read_text(encoding="utf-8"))
        for cell in nb["cells"]:
            for text in _texts(cell):
                seen.update((path.stem, t) for t in rounding_level_numbers(text))
    stale = [key for key in ALLOWED if key not in seen]
    assert not stale, f"ALLOWED entries no notebook prints any more (remove them): {stale}"


LECTURES = sorted((ROOT / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", LECTURES, ids=lambda p: p.stem)
def test_practice_solutions_store_no_output_and_are_collapsed(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    problems = []
    for i, cell in enumerate(code):
        src = "".join(cell["source"])
        if "yourturn.check(" not in src:
            continue
        if is_practice_solution(cell):
            flags = cell["metadata"].get("jupyter", {})
            if cell.get("outputs"):
                problems.append(f"code cell {i} (model solution) stores {len(cell['outputs'])} output(s)")
            if not flags.get("outputs_hidden"):
                problems.append(f"code cell {i} (model solution) has its output not collapsed (outputs_hidden)")
            if "quiet=True" not in src or not re.search(r"^assert yourturn\.check\(", src, re.M):
                problems.append(f"code cell {i} (model solution) must `assert yourturn.check(..., quiet=True)`")
        else:  # an exercise: its placeholder, then the collapsed model solution right after it
            key = re.search(r"yourturn\.check\(\s*[\"']([^\"']+)", src)
            nxt = code[i + 1] if i + 1 < len(code) else None
            if "..." not in src:
                problems.append(f"code cell {i} calls yourturn.check but is neither an exercise (a ...) "
                                "nor a collapsed model solution")
            elif key and not (nxt is not None and is_practice_solution(nxt) and key.group(1) in "".join(nxt["source"])):
                problems.append(f"code cell {i} (exercise {key.group(1)}) is not followed by its collapsed model solution")
    assert not problems, f"{path.name}:\n  " + "\n  ".join(problems)
