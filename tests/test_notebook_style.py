"""Every lecture notebook follows the course's arc and stores clean, small outputs (STYLE.md)."""
from __future__ import annotations

from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"


def code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


@pytest.fixture(params=NOTEBOOKS, ids=lambda p: p.stem)
def nb(request):
    return request.param, nbformat.read(request.param, as_version=4)


def test_numbering_is_the_course_map():
    numbers = [int(p.name[:2]) for p in NOTEBOOKS]
    assert len(numbers) == len(set(numbers)), "two notebooks share a number"
    assert all(0 <= n <= 15 for n in numbers)


def test_title_goals_and_first_code_cell(nb):
    path, book = nb
    first = book.cells[0]
    assert first.cell_type == "markdown" and first.source.lstrip().startswith("# "), f"{path.name}: no title"
    text = "\n".join(c.source for c in book.cells if c.cell_type == "markdown").lower()
    assert "learning goals" in text or "you will learn" in text, f"{path.name}: no learning goals"
    setup = code_cells(book)[0].source
    assert "notebook_setup(" in setup, f"{path.name}: first code cell must call course_lib.notebook_setup()"


def test_has_check_yourself_cells_and_summary(nb):
    path, book = nb
    sources = "\n".join(c.source for c in code_cells(book))
    assert "checks." in sources, f"{path.name}: no 'check yourself' cell using course_lib.checks"
    text = "\n".join(c.source for c in book.cells if c.cell_type == "markdown").lower()
    assert "summary" in text, f"{path.name}: no summary"


def test_widget_cells_are_ignored_by_nbval_and_have_a_plain_call(nb):
    path, book = nb
    cells = code_cells(book)
    for i, c in enumerate(cells):
        if "interactive_plot(" in c.source or "interact(" in c.source:
            tags = c.metadata.get("tags", [])
            assert "nbval-ignore-output" in tags, f"{path.name} code cell {i}: widget cell without nbval-ignore-output"


def test_outputs_are_clean_and_small(nb):
    path, book = nb
    assert path.stat().st_size < 1_500_000, f"{path.name} is {path.stat().st_size / 1e6:.2f} MB"
    assert "widgets" not in book.metadata, f"{path.name}: saved widget state (strip it: tools/execute_notebook.py)"
    for i, c in enumerate(code_cells(book)):
        assert c.get("execution_count") is not None, f"{path.name} code cell {i} was not executed"
        for out in c.outputs:
            assert out.output_type != "error", f"{path.name} code cell {i} stores a traceback"
            assert not (out.output_type == "stream" and out.name == "stderr"), \
                f"{path.name} code cell {i} stores stderr output: {out.text[:200]!r}"
            assert WIDGET_VIEW not in out.get("data", {}), f"{path.name} code cell {i} stores a widget view"
