#!/usr/bin/env python3
"""Execute notebooks in place, as CI will (python tools/execute_notebook.py notebooks/03_*.ipynb).

Runs each notebook top to bottom in its own folder with a fresh kernel, stores the outputs, then
removes what would break the notebook when opened unexecuted: widget-view outputs (their widget
state is not saved, so JupyterLab would show "Error displaying widget: model not found") and any
saved widget state. The model solutions of practice exercises (collapsed code cells that call
`yourturn.check`) keep no output and are collapsed in input and output: their check runs quietly
and asserts, so a wrong solution still fails here and under nbval, and no student sees an answer
printed under an exercise. Prints the size of each notebook; fails if one exceeds 1.5 MB.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
MAX_BYTES = 1_500_000


def strip_widgets(nb) -> int:
    """Drop widget-view outputs and saved widget state; return how many outputs were removed."""
    removed = 0
    nb.metadata.pop("widgets", None)
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        kept = []
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if WIDGET_VIEW in data:
                removed += 1
                continue
            kept.append(out)
        cell["outputs"] = kept
    return removed


def is_practice_solution(cell) -> bool:
    """A practice exercise's model solution: a code cell with its input collapsed that calls the check."""
    return (cell.get("cell_type") == "code" and "yourturn.check(" in "".join(cell.get("source", ""))
            and bool(cell.get("metadata", {}).get("jupyter", {}).get("source_hidden")))


def hide_practice_solutions(nb) -> int:
    """Strip the outputs of every practice solution and collapse its input and output; return how many."""
    n = 0
    for cell in nb.cells:
        if is_practice_solution(cell):
            cell["outputs"] = []
            cell.metadata.setdefault("jupyter", {}).update(source_hidden=True, outputs_hidden=True)
            n += 1
    return n


def execute(path: Path, timeout: int = 600) -> None:
    nb = nbformat.read(path, as_version=4)
    env_before = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    t0 = time.perf_counter()
    try:
        NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=False,
                       resources={"metadata": {"path": str(path.parent)}}).execute()
    finally:
        if env_before is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = env_before
    removed = strip_widgets(nb)
    hide_practice_solutions(nb)
    for cell in nb.cells:  # no per-cell timestamps: they change every run (and would reach the release)
        cell.metadata.pop("execution", None)
    nb.metadata["kernelspec"] = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}
    nbformat.write(nb, path)
    size = path.stat().st_size
    print(f"{path}: executed in {time.perf_counter() - t0:.1f} s, {removed} widget views stripped, "
          f"{size / 1e6:.2f} MB")
    if size > MAX_BYTES:
        raise SystemExit(f"{path} is {size / 1e6:.2f} MB, over the 1.5 MB limit: lower dpi or fewer figures")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("notebooks", nargs="+", type=Path)
    ap.add_argument("--timeout", type=int, default=600, help="per-cell timeout [s]")
    args = ap.parse_args(argv)
    for p in args.notebooks:
        execute(p, args.timeout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
