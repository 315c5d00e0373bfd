"""course_lib.widgets under a headless client (nbclient, as tools/execute_notebook.py and grading run).

The failure these tests guard against: a widget cell after which nbclient sat idle for the whole
cell timeout. nbclient mimics the front end's Output widget; every output captured by
``with out:`` made it send the widget's new state back to the kernel on the shell channel while
it was waiting there for the cell's reply, and now and then that reply was only seen when the
timeout ran out. `interactive_plot` now sets the Output widget's state from the kernel, so nbclient
has nothing to send back.
"""
from __future__ import annotations

import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.output_widget import OutputWidget
from nbformat.v4 import new_code_cell, new_notebook

ROOT = Path(__file__).resolve().parent.parent
OUTPUT_MODEL = "OutputModel"


@pytest.fixture(autouse=True)
def _inline_backend(monkeypatch):
    # the kernel inherits it, as under tools/execute_notebook.py
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")


def _client(nb, cwd: Path, timeout: int, **kw) -> NotebookClient:
    return NotebookClient(nb, timeout=timeout, kernel_name="python3",
                          resources={"metadata": {"path": str(cwd)}}, **kw)


def _output_widget_states(client: NotebookClient) -> list[dict]:
    return [s for s in client.widget_state.values() if s.get("_model_name") == OUTPUT_MODEL]


def test_interactive_plot_sends_figure_as_state_and_redraws(tmp_path, monkeypatch):
    """The figure reaches the front end as the Output widget's state; moving a slider replaces it.

    Reference property: nbclient's Output-widget mimic sends nothing to the kernel (zero
    shell-channel echoes), and the widget holds one PNG figure followed by the printed text.
    """
    echoes = []
    monkeypatch.setattr(OutputWidget, "send", lambda self, *a, **k: echoes.append(a))
    nb = new_notebook(cells=[
        new_code_cell("import matplotlib.pyplot as plt\n"
                      "import ipywidgets\n"
                      "from course_lib import widgets\n"
                      "def plot_line(slope=1.0, kind='solid'):\n"
                      "    fig, ax = plt.subplots(figsize=(3, 2))\n"
                      "    ax.plot([0, 1], [0, slope], linestyle=kind)\n"
                      "    print(f'slope {slope:.2f}')\n"
                      "    return fig\n"
                      "widgets.interactive_plot(plot_line, slope=(0.0, 2.0), kind=['solid', 'dashed'])"),
        # What a student's slider move does in the kernel: set the control's value.
        new_code_cell("from ipywidgets.widgets.widget import _instances\n"
                      "[w for w in _instances.values() if isinstance(w, ipywidgets.FloatSlider)][-1].value = 1.5\n"
                      "out = [w for w in _instances.values() if isinstance(w, ipywidgets.Output)][-1]\n"
                      "print([o['output_type'] for o in out.outputs], out.outputs[-1]['text'].strip())"),
    ])
    client = _client(nb, tmp_path, timeout=60)
    client.execute()
    assert echoes == [], "nbclient echoed Output-widget state to the kernel (the stall's trigger)"
    states = _output_widget_states(client)
    assert len(states) == 1
    kinds = [o["output_type"] for o in states[0]["outputs"]]
    assert kinds == ["display_data", "stream"], kinds
    assert "image/png" in states[0]["outputs"][0]["data"]
    assert states[0]["outputs"][1]["text"] == "slope 1.50\n"   # the redraw after the slider move
    assert nb.cells[1].outputs[0]["text"] == "['display_data', 'stream'] slope 1.50\n"
    assert nb.cells[0].outputs and nb.cells[0].outputs[0]["output_type"] == "display_data"
    assert all(o["output_type"] != "error" for c in nb.cells for o in c.outputs)


def test_a_failing_plot_function_shows_its_error_inside_the_widget(tmp_path):
    nb = new_notebook(cells=[new_code_cell(
        "from course_lib import widgets\n"
        "def plot_bad(a=1.0):\n"
        "    print('computing')\n"
        "    raise ValueError('a must be positive')\n"
        "widgets.interactive_plot(plot_bad, a=(0.0, 2.0))")])
    client = _client(nb, tmp_path, timeout=60)
    client.execute()
    (state,) = _output_widget_states(client)
    kinds = [o["output_type"] for o in state["outputs"]]
    assert kinds == ["stream", "error"], kinds
    assert state["outputs"][1]["ename"] == "ValueError"
    assert "a must be positive" in state["outputs"][1]["evalue"]


def test_notebook_08_widget_executes_under_a_60_s_cell_timeout_without_waiting_it_out():
    """Notebook 08's widget (nbclient used to wait out the timeout after it about every other run).

    Its cells as they stand in the notebook: the first (imports, notebook_setup), each widget cell with
    the plot function defined just before it and the plain call just after it (STYLE.md), which is
    where the wait showed. No cell may come near the timeout: a cell that waits it out is the stall,
    not slow code (a few seconds each, ten on a busy machine). The notebook's other cells are
    executed and compared by nbval.
    """
    path = ROOT / "notebooks" / "08_gnss_positioning.ipynb"
    nb = nbformat.read(path, as_version=4)
    code = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    widget = [i for i in code if "interactive_plot(" in nb.cells[i].source]
    assert widget, "notebook 08 has no interactive_plot cell any more: point this test at a notebook that has"
    keep = sorted({code[0]} | {j for i in widget for j in (i - 1, i, i + 1) if j in code})
    assert all("def " in nb.cells[i - 1].source for i in widget), "a widget cell without its plot function before it"
    nb.cells = [nb.cells[i] for i in keep]
    timeout = 60
    started, durations = {}, {}
    client = _client(nb, path.parent, timeout=timeout,
                     on_cell_start=lambda cell, cell_index: started.__setitem__(cell_index, time.monotonic()),
                     on_cell_executed=lambda cell, cell_index, execute_reply: durations.__setitem__(
                         cell_index, time.monotonic() - started[cell_index]))
    client.execute()
    assert len(durations) == len(keep)
    slowest = max(durations, key=durations.get)
    assert durations[slowest] < 0.8 * timeout, (
        f"cell {keep[slowest]} took {durations[slowest]:.0f} s of the {timeout} s timeout:\n"
        f"{nb.cells[slowest].source[:200]}")
    assert all(o.get("output_type") != "error" for c in nb.cells for o in c.get("outputs", []))
    assert len(_output_widget_states(client)) == len(widget)   # each widget's figure reached the front end
