"""The browser checks can fail: each known breakage, made on purpose, is flagged; a healthy widget is not.

The broken notebooks are written at run time into the server's temporary copy (never into the
repository, where nbval would collect them).
"""
from __future__ import annotations

import time

import nbformat
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook, new_output

from .student import Outcome, exercise_controls, open_notebook, problems, run_all

pytestmark = pytest.mark.e2e
KERNELSPEC = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}


def _write(lab, name: str, cells, kernelspec=KERNELSPEC, trust=True) -> str:
    nb = new_notebook(cells=[new_markdown_cell(f"# {name}"), *cells])
    nb.metadata["kernelspec"] = kernelspec
    path = lab.root / "selftest" / f"{name}.ipynb"
    path.parent.mkdir(exist_ok=True)
    nbformat.write(nb, path)
    if trust:
        lab.trust(path)
    return path.relative_to(lab.root).as_posix()


def _has(found: list[str], *words: str) -> bool:
    return any(all(w.lower() in p.lower() for w in words) for p in found)


PLOT_FN = '''
import matplotlib.pyplot as plt
from course_lib import widgets

def plot_line(slope=1.0, kind="solid"):
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1], [0, {slope}], linestyle={kind})
    return fig
'''


def test_a_widget_of_a_mismatched_model_version_is_flagged(lab, page):
    rel = _write(lab, "mismatched_version", [new_code_cell(
        "import ipywidgets as W\nfrom traitlets import Unicode\n\n"
        "class MismatchedSlider(W.IntSlider):\n"
        "    _model_module_version = Unicode('99.0.0').tag(sync=True)\n"
        "    _view_module_version = Unicode('99.0.0').tag(sync=True)\n\n"
        "MismatchedSlider(value=3, description='mismatched')")])
    open_notebook(page, lab.lab_url(rel))
    run_all(page)
    found = problems(page, lab.root / rel, ran=True, console_errors=page.js_errors)
    assert _has(found, "cell 1", "javascript error"), found


def test_a_stale_saved_widget_output_is_flagged_before_running(lab, page):
    stale = new_code_cell("import ipywidgets as W\nW.IntSlider(value=3)", execution_count=1, outputs=[
        new_output("display_data", data={
            "application/vnd.jupyter.widget-view+json": {"model_id": "0123456789abcdef0123456789abcdef",
                                                         "version_major": 2, "version_minor": 0},
            "text/plain": "IntSlider(value=3)"})])
    rel = _write(lab, "stale_widget_view", [stale])  # saved view, no saved widget state
    open_notebook(page, lab.lab_url(rel))
    # The widget manager renders its error only once the kernel connection is up: poll for it.
    deadline = time.monotonic() + 60
    while True:
        found = problems(page, lab.root / rel, ran=False, console_errors=page.js_errors)
        if _has(found, "cell 1", "Error displaying widget") or time.monotonic() > deadline:
            break
        page.wait_for_timeout(1000)
    assert _has(found, "cell 1", "Error displaying widget"), found


def test_a_slider_whose_figure_does_not_change_a_blank_figure_and_errors_are_flagged(lab, page):
    rel = _write(lab, "frozen_slider", [
        new_code_cell(PLOT_FN.format(slope="1.0", kind="'solid'")),  # ignores its arguments
        new_code_cell('widgets.interactive_plot(plot_line, slope=(0.0, 2.0), kind=["solid", "dashed"])'),
        new_code_cell('import sys\nprint("careful", file=sys.stderr)'),
        new_code_cell('fig, ax = plt.subplots(figsize=(3, 2))  # a figure with nothing visible drawn\n'
                      'ax.set_axis_off()\nax.plot([0, 1], [0, 1], color="white")\nfig'),
        new_code_cell('raise ValueError("a failing cell")'),
    ])
    open_notebook(page, lab.lab_url(rel))
    run_all(page)
    outcome = Outcome(problems=problems(page, lab.root / rel, ran=True, console_errors=page.js_errors))
    exercise_controls(page, outcome)
    found = outcome.problems
    assert _has(found, "cell 2", "slider 'slope'", "key", "did not change"), found
    assert _has(found, "cell 2", "slider 'slope'", "mouse drag", "did not change"), found
    assert _has(found, "cell 2", "dropdown 'kind'", "did not change"), found
    assert _has(found, "cell 3", "stderr", "careful"), found
    assert _has(found, "cell 4", "figure is blank"), found
    assert _has(found, "cell 5", "ValueError"), found


def test_a_notebook_with_an_unknown_kernel_shows_a_dialog_and_is_flagged(lab, page):
    rel = _write(lab, "unknown_kernel", [new_code_cell("1 + 1")],
                 kernelspec={"display_name": "Nope", "language": "python", "name": "no-such-kernel"})
    open_notebook(page, lab.lab_url(rel))
    found = problems(page, lab.root / rel, ran=False, console_errors=page.js_errors)
    assert _has(found, "dialog"), found


def test_a_healthy_widget_passes(lab, page):
    """The control case: the same widget with a figure that uses its arguments gives no problem."""
    rel = _write(lab, "healthy_widget", [
        new_code_cell(PLOT_FN.format(slope="slope", kind="kind")),
        new_code_cell('widgets.interactive_plot(plot_line, slope=(0.0, 2.0), kind=["solid", "dashed"])'),
    ])
    open_notebook(page, lab.lab_url(rel))
    run_all(page)
    outcome = Outcome(problems=problems(page, lab.root / rel, ran=True, console_errors=page.js_errors))
    exercise_controls(page, outcome)
    assert outcome.problems == [], outcome.problems
    assert outcome.controls_moved == 3, outcome.log  # dropdown, slider by key, slider by mouse
