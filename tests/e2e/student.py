"""What a student does and sees in JupyterLab, as functions on a Playwright page.

`open_notebook` opens one notebook alone in a fresh workspace, `run_all` runs it from the Run
menu, `problems` lists everything a student would call broken (error text, stderr, widget errors,
a widget shown as plain text or not at all, an open dialog, a cell that never ran), and
`exercise_controls` moves every slider (keyboard, and one real mouse drag per widget) and changes
every dropdown, and reports each control whose figure did not change.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

# Text that only appears when something is broken. Widget failures in ipywidgets 8: a saved view
# whose model is gone ("Error displaying widget: model not found"), a model the page cannot
# load, e.g. a version mismatch ("Failed to create view ... Click to show javascript error").
ERROR_TEXT = re.compile(r"Error displaying widget|Click to show javascript error|Failed to (create|render|load)"
                        r"|model not found|Traceback \(most recent call last\)|Javascript Error", re.I)
# What an output shows when the widget extension is missing: the widget's text fallback.
WIDGET_REPR = re.compile(r"^\s*(VBox|HBox|Box|interactive|Output|Dropdown|Button|Checkbox|Tab|Accordion|"
                         r"\w*Slider|\w*Text|\w*Progress)\((children|value|description|layout|outputs)=")
WIDGET_CALL = re.compile(r"\binteractive_plot\(|\binteract(ive)?\(|\bwidgets?\.\w+\(|\bW\.\w+\(")
REDRAW_TIMEOUT_S = 60


@dataclass
class Outcome:
    """What happened to one notebook in the browser."""
    problems: list[str] = field(default_factory=list)
    controls_moved: int = 0
    widget_cells: list[int] = field(default_factory=list)
    log: list[str] = field(default_factory=list)


# --- opening, running, waiting --------------------------------------------------------------

def open_notebook(page, url: str, timeout_s: float = 90) -> None:
    page.goto(url)
    page.wait_for_selector(".jp-NotebookPanel .jp-Notebook", timeout=timeout_s * 1000)
    wait_settled(page, timeout_s)


# The notebook panel is watched by a MutationObserver (installed on first use in each page), so
# "nothing changed for quiet_s" is exact rather than sampled; the wait runs inside the page.
_WATCH_JS = """() => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
  if (!panel) return false;
  if (window.__e2eWatched !== panel) {
    if (window.__e2eObserver) window.__e2eObserver.disconnect();
    window.__e2eLastChange = performance.now();
    window.__e2eObserver = new MutationObserver(() => { window.__e2eLastChange = performance.now(); });
    window.__e2eObserver.observe(panel, {subtree: true, childList: true, attributes: true, characterData: true});
    window.__e2eWatched = panel;
  }
  return true;
}"""

_STATE_JS = """() => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
  if (!panel) return null;
  const ind = panel.querySelector('.jp-Notebook-ExecutionIndicator');
  const prompts = [...panel.querySelectorAll('.jp-CodeCell .jp-InputPrompt')].map(p => p.textContent.trim());
  return {status: ind ? ind.dataset.status : 'none', busy: prompts.some(p => p.includes('*')),
          quietMs: window.__e2eWatched === panel ? performance.now() - window.__e2eLastChange : 0,
          dialog: !!document.querySelector('.jp-Dialog')};
}"""

# Settled: a dialog is open (nothing settles behind a modal dialog; `problems` reports it), or the
# kernel is idle, no cell is queued and the notebook has not changed for quietMs.
_SETTLED_JS = "([quietMs]) => { (" + _WATCH_JS + ")(); const s = (" + _STATE_JS + """)();
  return !!s && (s.dialog || (s.status === 'idle' && !s.busy && s.quietMs >= quietMs)); }"""


def wait_settled(page, timeout_s: float = 120, quiet_s: float = 1.5) -> None:
    """Wait until the kernel is idle, no cell is queued, and the notebook stopped changing for quiet_s.

    Returns early when a dialog is open (nothing settles behind a modal dialog; `problems` reports it).
    """
    try:
        page.wait_for_function(_SETTLED_JS, arg=[quiet_s * 1000], polling=100, timeout=timeout_s * 1000)
    except Exception as e:
        if "Timeout" not in type(e).__name__ and "Timeout" not in str(e):
            raise
        raise TimeoutError(f"the notebook did not settle within {timeout_s} s "
                           f"(last state {page.evaluate(_STATE_JS)})") from None


def run_all(page, timeout_s: float = 300) -> None:
    """Run > Run All Cells, as a student would, then wait for every cell to finish."""
    page.locator(".lm-MenuBar-itemLabel", has_text=re.compile(r"^Run$")).click()
    page.locator("li.lm-Menu-item[data-command='runmenu:run-all']").click()
    # The run starts asynchronously: wait until some cell is queued or has run, then for the end.
    page.wait_for_function("""() => [...document.querySelectorAll('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-CodeCell .jp-InputPrompt')]
                              .some(p => /\\[(\\*|\\d+)\\]/.test(p.textContent)) || !!document.querySelector('.jp-Dialog')""",
                           timeout=60_000)
    wait_settled(page, timeout_s)


# --- what a student sees --------------------------------------------------------------------

_CELLS_JS = """() => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
  const cells = [...panel.querySelectorAll('.jp-Notebook .jp-Cell')];
  return cells.map(cell => {
    const outs = [...cell.querySelectorAll('.jp-Cell-outputArea > .jp-OutputArea-child > .jp-OutputArea-output')];
    const widgets = [...cell.querySelectorAll('.jp-Cell-outputArea .jupyter-widgets')]
        .filter(w => !w.parentElement.closest('.jupyter-widgets'));
    return {
      code: cell.classList.contains('jp-CodeCell'),
      prompt: (cell.querySelector('.jp-InputPrompt') || {textContent: ''}).textContent.trim(),
      collapsed: !!cell.querySelector('.jp-InputPlaceholder') ||
                 !!cell.querySelector('.jp-Cell-inputWrapper.lm-mod-hidden'),
      outputs: outs.map(o => ({mime: o.dataset.mimeType || (o.querySelector('.jupyter-widgets') ? 'widget' : ''),
                               text: (o.innerText || '').slice(0, 2000)})),
      stderr: [...cell.querySelectorAll('[data-mime-type="application/vnd.jupyter.stderr"]')].map(e => e.innerText.slice(0, 300)),
      widgetErrors: [...cell.querySelectorAll('.jupyter-widgets.jp-mod-error, .widget-error, .jupyter-widgets-error-widget')]
          .map(e => (e.innerText || e.className).slice(0, 300)),
      widgets: widgets.map(w => { const r = w.getBoundingClientRect(); const st = getComputedStyle(w);
          return {w: r.width, h: r.height, hidden: st.display === 'none' || st.visibility === 'hidden', cls: w.className}; }),
    };
  });
}"""


_BLANK_JS = """async () => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
  const cells = [...panel.querySelectorAll('.jp-Notebook .jp-Cell')];
  const found = [];
  for (let i = 0; i < cells.length; i++) {
    for (const img of cells[i].querySelectorAll('.jp-OutputArea-output img')) {
      try { await img.decode(); } catch (e) { found.push([i, 'broken', img.naturalWidth, img.naturalHeight]); continue; }
      const w = Math.max(1, Math.min(240, img.naturalWidth)), h = Math.max(1, Math.round(img.naturalHeight * w / img.naturalWidth));
      const c = document.createElement('canvas'); c.width = w; c.height = h;
      const g = c.getContext('2d'); g.drawImage(img, 0, 0, w, h);
      const d = g.getImageData(0, 0, w, h).data;
      let ink = 0;
      for (let k = 0; k < d.length; k += 4)
        if (Math.abs(d[k] - d[0]) + Math.abs(d[k+1] - d[1]) + Math.abs(d[k+2] - d[2]) > 60) ink++;
      if (ink < 0.002 * w * h) found.push([i, 'blank', img.naturalWidth, img.naturalHeight]);
    }
  }
  return found;
}"""


def _first_line(text: str, n: int = 160) -> str:
    """The telling line of an output: a traceback's exception line, else the first non-empty line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if re.match(r"^\w*(Error|Exception|Warning)\b", ln)]
    return (errors[-1] if errors else lines[0] if lines else "")[:n]


def problems(page, nb_path: Path | None = None, *, ran: bool, console_errors=()) -> list[str]:
    """Everything on the page a student would call broken, one line each (empty list: all good)."""
    found: list[str] = []
    for d in page.locator(".jp-Dialog").all():
        found.append(f"a dialog is open: {_first_line(d.inner_text(), 200)!r}")
    cells = page.evaluate(_CELLS_JS)
    source = nbformat.read(nb_path, as_version=4).cells if nb_path else None
    if source is not None and len(source) != len(cells):
        found.append(f"the page shows {len(cells)} cells, the file has {len(source)}")
    for i, c in enumerate(cells):
        where = f"cell {i}"
        for text in c["stderr"]:
            found.append(f"{where}: error or stderr output: {_first_line(text)!r}")
        for text in c["widgetErrors"]:
            found.append(f"{where}: widget error: {_first_line(text)!r}")
        for o in c["outputs"]:
            if o["mime"] == "application/vnd.jupyter.stderr":
                continue  # reported above
            m = ERROR_TEXT.search(o["text"])
            if m:
                found.append(f"{where}: error text {m.group(0)!r} in output: {_first_line(o['text'])!r}")
            elif o["mime"] == "text/plain" and WIDGET_REPR.search(o["text"]):
                found.append(f"{where}: a widget is shown as text (widget extension not loaded?): "
                             f"{_first_line(o['text'], 80)!r}")
        for w in c["widgets"]:
            if w["hidden"] or w["w"] < 2 or w["h"] < 2:
                found.append(f"{where}: a widget is not visible ({w['w']:.0f}x{w['h']:.0f} px, {w['cls'][:60]})")
        if ran and c["code"]:
            if c.get("collapsed"):  # a model solution asserts its check quietly: only a failure shows (above)
                pass
            elif not re.fullmatch(r"\[\d+\]:", c["prompt"]):
                found.append(f"{where}: did not run (prompt {c['prompt']!r})")
            elif source is not None and i < len(source) and WIDGET_CALL.search(source[i].source) \
                    and "interactive_plot(" in source[i].source and not c["widgets"]:
                found.append(f"{where}: calls interactive_plot but shows no widget")
    for i, kind, w, h in page.evaluate(_BLANK_JS):
        found.append(f"cell {i}: a figure is {kind} ({w}x{h} px image with nothing drawn)" if kind == "blank"
                     else f"cell {i}: an image does not load")
    found += [f"javascript error in the page: {e}" for e in console_errors]
    return found


# --- moving the controls --------------------------------------------------------------------

_SIGNATURE_JS = """(cellIndex) => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden)');
  const cell = panel.querySelectorAll('.jp-Notebook .jp-Cell')[cellIndex];
  let s = '';
  for (const o of cell.querySelectorAll('.widget-output')) {
    for (const img of o.querySelectorAll('img')) s += img.src;
    s += o.innerText;
  }
  let h = 0; for (let i = 0; i < s.length; i++) h = (h * 31 + s.charCodeAt(i)) | 0;
  return s.length ? `${s.length}:${h}` : '';
}"""


def _signature(page, cell_index: int) -> str:
    return page.evaluate(_SIGNATURE_JS, cell_index)


# After a control moved: redrawn as soon as the figure differs and the page has settled briefly
# (REDRAWN_QUIET_S); "not redrawn" only with the old patience: at least 0.4 s for the comm message
# to reach the kernel, then idle and unchanged for NOT_REDRAWN_QUIET_S.
REDRAWN_QUIET_S, NOT_REDRAWN_QUIET_S = 0.5, 1.5
_REDRAW_JS = "([cellIndex, before, t0, quietRedrawn, quietNot]) => { const sig = (" + _SIGNATURE_JS + \
    ")(cellIndex); const settled = (" + _SETTLED_JS + """);
  if (sig !== before) return settled([quietRedrawn]) ? 'redrawn' : false;
  return performance.now() - t0 >= 400 && settled([quietNot]) ? 'same' : false; }"""


def _wait_redraw(page, cell_index: int, before: str) -> bool:
    """True when the figure of the cell differs from `before` once the kernel is idle and the page quiet."""
    t0 = page.evaluate("() => performance.now()")
    try:
        verdict = page.wait_for_function(
            _REDRAW_JS, arg=[cell_index, before, t0, REDRAWN_QUIET_S * 1000, NOT_REDRAWN_QUIET_S * 1000],
            polling=100, timeout=REDRAW_TIMEOUT_S * 1000).json_value()
    except Exception as e:
        if "Timeout" not in type(e).__name__ and "Timeout" not in str(e):
            raise
        raise TimeoutError(f"cell {cell_index} did not settle within {REDRAW_TIMEOUT_S} s after a control "
                           f"moved (last state {page.evaluate(_STATE_JS)})") from None
    return verdict == "redrawn"


def exercise_controls(page, outcome: Outcome) -> None:
    """Change every dropdown, then move every slider (keyboard; the first slider of each widget also
    by a mouse drag); a control whose figure does not change is a problem."""
    cells = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook .jp-Cell")
    for ci in range(cells.count()):
        cell = cells.nth(ci)
        handles = cell.locator(".jp-Cell-outputArea .widget-slider .noUi-handle")
        selects = cell.locator(".jp-Cell-outputArea .widget-dropdown select")
        if handles.count() == 0 and selects.count() == 0:
            continue
        outcome.widget_cells.append(ci)
        if not _signature(page, ci):
            outcome.problems.append(f"cell {ci}: a widget with controls but no figure or output")
            continue
        for k in range(selects.count()):
            s = selects.nth(k)
            s.scroll_into_view_if_needed()
            options = s.locator("option").evaluate_all("os => os.map(o => o.value)")
            current = s.input_value()
            label = _label(s)
            # Some choices legitimately coincide at some settings: any other choice redrawing counts.
            for other in [o for o in options if o != current]:
                before = _signature(page, ci)
                s.select_option(other)
                outcome.controls_moved += 1
                if _wait_redraw(page, ci, before):
                    outcome.log.append(f"cell {ci}: dropdown {label} -> {other}: redrawn")
                    break
            else:
                outcome.problems.append(f"cell {ci}: dropdown {label!r} set to each of {options} "
                                        f"but the figure did not change")
            # back to the default, so the sliders are moved where the widget was designed to start
            # (a kernel width does nothing under L2, say)
            before = _signature(page, ci)
            s.select_option(current)
            _wait_redraw(page, ci, before)
        for k in range(handles.count()):
            h = handles.nth(k)
            label = _label(h)
            h.scroll_into_view_if_needed()
            # keyboard: one step towards the side with room
            # aria-valuenow is rounded to one decimal; aria-valuetext carries the value itself
            before, v0, shown = _signature(page, ci), h.get_attribute("aria-valuetext"), _readout(h)
            key = "ArrowLeft" if float(v0) >= float(h.get_attribute("aria-valuemax")) else "ArrowRight"
            h.focus()
            h.press(key)
            _check_moved(page, outcome, ci, label, f"key {key}", h, v0, before, shown)
            if k == 0:
                # a real mouse drag of the handle along the track, to about 30% or 70% of its length
                before, v0, shown = _signature(page, ci), h.get_attribute("aria-valuetext"), _readout(h)
                track = h.locator("xpath=ancestor::div[contains(@class,'noUi-base')]").bounding_box()
                hb = h.bounding_box()
                x0, y0 = hb["x"] + hb["width"] / 2, hb["y"] + hb["height"] / 2
                frac = 0.3 if x0 > track["x"] + track["width"] / 2 else 0.7
                x1 = track["x"] + frac * track["width"]
                page.mouse.move(x0, y0)
                page.mouse.down()
                page.mouse.move(x1, y0, steps=8)
                page.mouse.up()
                _check_moved(page, outcome, ci, label, "mouse drag", h, v0, before, shown)
def _label(control) -> str:
    return control.locator("xpath=ancestor::div[contains(@class,'widget-inline-hbox')][1]//label").first.inner_text()


def _readout(handle) -> str:
    """The value as the student reads it beside the slider (log sliders: the value, not its exponent)."""
    return handle.locator("xpath=ancestor::div[contains(@class,'widget-slider')][1]//div[contains(@class,'widget-readout')]").first.inner_text()


def _check_moved(page, outcome: Outcome, ci: int, label: str, how: str, handle, v0: str, before: str,
                 shown: str) -> None:
    outcome.controls_moved += 1
    try:
        page.wait_for_function("([h, v]) => h.getAttribute('aria-valuetext') !== v", arg=[handle.element_handle(), v0],
                               timeout=5000)
    except Exception:
        outcome.problems.append(f"cell {ci}: slider {label!r} did not move on {how}")
        return
    redrawn = _wait_redraw(page, ci, before)
    moved = f"{shown} -> {_readout(handle)} by {how}"
    if redrawn:
        outcome.log.append(f"cell {ci}: slider {label} {moved}: redrawn")
    else:
        outcome.problems.append(f"cell {ci}: slider {label!r} moved {moved} but the figure did not change")


# --- artifacts ------------------------------------------------------------------------------

# Every image decoded, then two animation frames: JupyterLab's layout (Lumino runs it on animation
# frames) has caught up with a resize or a scroll before the picture is taken.
_PAINTED_JS = """async () => {
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  for (let k = 0; k < 2; k++) await new Promise(r => requestAnimationFrame(() => r()));
}"""

def screenshot(page, path: Path, max_height_px: int = 50000) -> None:
    """The whole notebook in one image: the viewport is stretched to the notebook's height."""
    path.parent.mkdir(parents=True, exist_ok=True)
    vp = page.viewport_size
    outer = ".jp-NotebookPanel:not(.lm-mod-hidden) .jp-WindowedPanel-outer"
    try:
        for _ in range(3):  # the page re-lays out when stretched: measure again until it fits
            height = page.evaluate(f"() => (document.querySelector('{outer}') || document.body).scrollHeight")
            want = int(min(max(vp["height"], height + 160), max_height_px))
            if want == page.viewport_size["height"]:
                break
            page.set_viewport_size({"width": vp["width"], "height": want})
            page.evaluate(_PAINTED_JS)
        page.evaluate(f"() => {{ const o = document.querySelector('{outer}'); if (o) o.scrollTop = 0; }}")
        page.evaluate(_PAINTED_JS)
        page.screenshot(path=str(path))
    finally:
        page.set_viewport_size(vp)


def screenshot_cell(page, cell_index: int, path: Path) -> None:
    """One cell (a widget with its figure), as the student sees it after moving its controls."""
    cell = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Notebook .jp-Cell").nth(cell_index)
    cell.scroll_into_view_if_needed()
    page.evaluate(_PAINTED_JS)
    cell.screenshot(path=str(path))
