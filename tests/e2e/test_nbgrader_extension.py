"""The nbgrader JupyterLab extension loads: its menu, the formgrader listing the assignment, the
assignment list, the create-assignment sidebar, and the Validate button on a student notebook."""
from __future__ import annotations

import re
import secrets

import pytest

from .student import open_notebook

pytestmark = pytest.mark.e2e
MENU = ("nbgrader:open-assignment-list", "nbgrader:open-course-list", "nbgrader:open-formgrader",
        "nbgrader:open-create-assignment")


def _open_from_menu(page, command: str) -> None:
    page.locator(".lm-MenuBar-itemLabel", has_text=re.compile(r"^Nbgrader$")).click()
    page.locator(f"li.lm-Menu-item[data-command='{command}']").click()


def test_formgrader_and_assignment_list_are_visible_to_an_instructor(lab, page, artifacts):
    page.goto(f"{lab.url}/lab/workspaces/{secrets.token_hex(6)}?reset&token={lab.token}")
    page.locator(".lm-MenuBar-itemLabel", has_text=re.compile(r"^Nbgrader$")).click()
    commands = page.locator("li.lm-Menu-item").evaluate_all("els => els.map(e => e.dataset.command)")
    page.keyboard.press("Escape")
    assert set(MENU) <= set(commands), f"Nbgrader menu lacks {set(MENU) - set(commands)}"

    _open_from_menu(page, "nbgrader:open-formgrader")
    frame = page.frame_locator("iframe[src*='formgrader']")
    row = frame.locator("table tr", has_text="assignment2")
    row.first.wait_for(timeout=60_000)  # the assignment of solutions/ appears in Manage Assignments
    body = frame.locator("body").inner_text()
    assert "Manage Assignments" in body
    assert not re.search(r"error|does not exist", body, re.I), body[:2000]
    page.screenshot(path=str(artifacts / "nbgrader-formgrader.png"))

    _open_from_menu(page, "nbgrader:open-assignment-list")
    panel = page.locator(".lm-DockPanel-widget:not(.lm-mod-hidden)", has_text="Released assignments")
    panel.wait_for(timeout=30_000)
    page.wait_for_timeout(2000)  # the lists load from the server
    text = panel.inner_text()
    for heading in ("Released assignments", "Downloaded assignments", "Submitted assignments"):
        assert heading in text
    assert not re.search(r"error|does not exist", text, re.I), text[:2000]
    page.screenshot(path=str(artifacts / "nbgrader-assignment-list.png"))
    assert page.locator(".jp-Dialog").count() == 0
    assert page.js_errors == [], page.js_errors


def test_student_notebook_has_the_validate_button(lab, page):
    rel = next(p.relative_to(lab.root).as_posix() for p in sorted(lab.root.glob("exercises/*/*.ipynb")))
    open_notebook(page, lab.lab_url(rel))
    button = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Toolbar", has_text="Validate")
    assert button.is_visible(), f"{rel}: no Validate button in the notebook toolbar"
