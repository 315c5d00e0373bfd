"""Notebook 16's widgets draw something: after a change of every control, each widget's output holds
a figure with at least one axis (a plot function that returned None once left an empty figure)."""
from __future__ import annotations

import ast
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from course_lib import rtk, widgets  # noqa: E402

NB = Path(__file__).resolve().parent.parent / "notebooks" / "16_rtk_carrier_phase.ipynb"


def _cells():
    return ["".join(c["source"]) for c in json.loads(NB.read_text())["cells"] if c["cell_type"] == "code"]


def _widget_calls():
    """(function name, {control: spec}) of every widgets.interactive_plot call in the notebook."""
    out = []
    for src in _cells():
        for node in ast.walk(ast.parse(src)):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "interactive_plot"):
                out.append((node.args[0].id, {k.arg: ast.literal_eval(k.value) for k in node.keywords}))
    return out


def _define(name):
    ns = {"np": np, "plt": plt, "rtk": rtk}
    src = next(s for s in _cells() if f"def {name}(" in s)
    exec(compile(src, str(NB), "exec"), ns)
    return ns[name]


def test_notebook_16_has_widgets():
    assert _widget_calls(), "notebook 16 has no widgets.interactive_plot call"


@pytest.mark.parametrize("name, specs", _widget_calls())
def test_every_control_redraws_a_figure_with_axes(name, specs, monkeypatch):
    fn = _define(name)
    axes_seen = []

    def recorded(**kw):
        fig = fn(**kw)
        # returning None relies on the current figure, which plt.show() has closed under the inline
        # backend of notebooks: the widget then shows an empty figure
        assert fig is not None, f"{name} returns None instead of its figure"
        axes_seen.append(len(fig.axes))
        return fig

    recorded.__signature__ = __import__("inspect").signature(fn)
    recorded.__name__ = fn.__name__
    shown = []
    monkeypatch.setattr(widgets, "display", lambda box: shown.append(box))
    widgets.interactive_plot(recorded, **specs)
    box = shown[0]
    out = box.children[-1]
    sliders = [w for row in box.children[:-1] for w in row.children]
    assert len(sliders) == len(specs)
    for s in sliders:
        n_before = len(axes_seen)
        s.value = s.max if s.value != s.max else s.min
        assert len(axes_seen) == n_before + 1, f"changing {s.description} did not redraw"
        assert axes_seen[-1] >= 1, f"after changing {s.description} the figure has no axis"
        figs = [o["data"].get("text/plain", "") for o in out.outputs if o.get("output_type") == "display_data"]
        assert figs and "Figure" in figs[0] and "with 0 Axes" not in figs[0], \
            f"after changing {s.description} the widget shows no figure with axes: {figs}"
