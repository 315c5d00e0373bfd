"""No measured figure typed by hand in the Markdown of notebooks 08-14 and the README.

nbval compares code outputs, never Markdown: a result quoted in prose ("the EKF reaches 5.9 m")
drifts silently from the table it came from when a model or a default changes. A sentence that
quotes a result is therefore rendered from the computed value in a code cell
(``display(Markdown(f"... {x:.1f} m ..."))``), where nbval compares it.

This test scans every Markdown cell (code spans and fenced code removed) for a number followed by
one of the units m, m/s, s, % or px, and fails on each one that is not a constant of the problem:
a sigma, a rate, a duration or window chosen for the experiment, a literature value, the given
data of an exercise. Those are allowed by the short explicit list ALLOWED below, each entry a
phrase of the notebook that contains the number (so the entry stops matching when the sentence
changes, and has to be looked at again).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(p for p in (ROOT / "notebooks").glob("*.ipynb") if "08" <= p.name[:2] <= "14")

UNIT = r"(?:m/s|m|s|%|px)"
NUMBER = r"\d+(?:[.,]\d+)*"
# a number (or a range "2-10", "12 to 14") followed by a unit; not part of a word, a LaTeX
# exponent or subscript, and not followed by more letters ("ms", "km" are not matched as m, s)
FIGURE = re.compile(rf"(?<![\w.^_{{]){NUMBER}(?:\s*(?:to|-|–|and|or)\s*{NUMBER})*\s?{UNIT}(?![\w/²³^])")

# Constants of the problem, by file prefix: phrases that contain the number (see the module doc).
ALLOWED = {
    "08": [
        # the error-budget table: textbook sizes, not results of the kit
        "broadcast model, residual about 1 m", "2-10 m at zenith", "2.3 m at zenith, about 13 m at 10°",
        "broadcast ephemeris error | about 1 m", "0.3-3 m, grows", "0.5-5 m, slowly",
        "buildings of 20-120 m",                       # the scenario's street canyon
        "blocked by a 60 m building 20 m away",        # a worked geometry example
        'size as "1~2 m"',                             # the slide, quoted
    ],
    "09": ["the prior's 10 m", "We simulate 120 s"],
    "10": ["(n - 2m + 1)", "x_{i+2m}", "read at $\\tau$ = 1 s", "line at 1 s",  # the Allan formula and its reading
           "correlation time 30 s against 10 s per position",             # the preset's constants
           "10 s of data per position", "after 10 s, after 60 s", "bias of 0.02 m/s", "after 30 s, in metres",
           "reads 9.83 m/s", "-9.79 m/s"],
    "11": ["over the 30 s outage of section 5", "$t$ = 300 s", "through the 30 s outage",  # the outage, as set
           "with a 30 s outage", "from 300 to 330 s", "for 30 s the INS alone", "error of 0.2 m/s",
           "bias of 0.01 m/s", "after 10 s, in metres", "bridge a 30 s outage"],
    "12": ["a 30 m NLOS error on a 3 m sigma"],         # the data of an exercise
    "13": ["(600 s at 1 Hz", "first 240 s",          # the length of the drive and of its part
           "$\\Delta t$ = 2 s",                          # the data of an exercise
           "10 m turns the line of sight",               # a worked example
           "95 %; a graph has no hard gate",             # the gate's probability
           "from 20 s on"],                              # the start-up stretch reported apart
    "14": ["$\\sigma_0$ = 1 m", "$\\sigma_0$ = 0.1 m/s",  # the goGPS model's constants
           "BDT = GPST - 14 s",                         # the BeiDou time offset
           "a 95 % chi-square gate",                    # the gate's probability
           "from 20 s on"],                             # the start-up stretch reported apart
    "README": ["run 30 s", "a pixel within 0.01 px",   # a grading time limit; the stated tolerance
               "50 %",                                    # the partial-credit policy's default shares
               "470 s of 100 Hz IMU"],                    # what the KITTI files hold (their length and rate)
}


def _prose(text: str) -> str:
    """Markdown without fenced code and code spans (code is compared by nbval, not scanned)."""
    text = re.sub(r"```.*?```", " ", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", " ", text)


def _allowed_spans(text: str, phrases) -> list:
    spans = []
    for phrase in phrases:
        start = text.find(phrase)
        while start >= 0:
            spans.append((start, start + len(phrase)))
            start = text.find(phrase, start + 1)
    return spans


def quoted_figures(text: str, phrases) -> list:
    """The figures with a unit in `text` that no allowed phrase covers: [(figure, context)]."""
    text = re.sub(r"\s+", " ", _prose(text))          # line breaks do not matter to a phrase
    spans = _allowed_spans(text, [re.sub(r"\s+", " ", p) for p in phrases])
    out = []
    for m in FIGURE.finditer(text):
        if any(a <= m.start() and m.end() <= b for a, b in spans):
            continue
        context = text[max(0, m.start() - 50):m.end() + 20]
        out.append((m.group(0), context))
    return out


def _markdown_cells(path: Path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "markdown":
            yield i, "".join(cell["source"])


def _report(where: str, found: list) -> str:
    lines = [f"{where}: {fig!r} in '...{ctx}...'" for fig, ctx in found]
    return ("Measured figures typed by hand in Markdown (render them from the computed value with "
            "IPython.display.Markdown, or add a constant of the problem to ALLOWED):\n" + "\n".join(lines))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name[:2])
def test_notebook_prose_quotes_no_measured_figure(path):
    phrases = ALLOWED.get(path.name[:2], [])
    found = []
    for i, text in _markdown_cells(path):
        found += [(fig, f"cell {i}: {ctx}") for fig, ctx in quoted_figures(text, phrases)]
    assert not found, _report(path.name, found)


def test_readme_quotes_no_measured_figure():
    found = quoted_figures((ROOT / "README.md").read_text(encoding="utf-8"), ALLOWED["README"])
    assert not found, _report("README.md", found)


def test_the_scan_finds_what_it_must():
    """The scanner itself: figures with units are found, constants listed are not, code is skipped."""
    text = ("The EKF reaches 5.9 m (std 4.9 m), 95 % within 15 m, 12 to 14 m without the gate, "
            "velocity 0.2 m/s, 3 px; `x = 5 m` in code; 10 ms and 300 km are other units; $10^{-8}$ m.")
    found = [f for f, _ in quoted_figures(text, [])]
    assert found == ["5.9 m", "4.9 m", "95 %", "15 m", "12 to 14 m", "0.2 m/s", "3 px"]
    assert quoted_figures("a sigma of 3 m is assumed", ["sigma of 3 m"]) == []
    assert [f for f, _ in quoted_figures("a sigma of 3 m, an error of 7 m", ["sigma of 3 m"])] == ["7 m"]
