"""A whole course on a real local hub (`course.py hub`, README "For instructors: a course on a hub"), in the browser.

Three students and one instructor log in. Each student fetches Assignment 2 from the Assignments
tab, answers it (right, half right, blank) and submits; a fourth student never submits. The
instructor collects from the exchange, grades with the kit's grader and releases the feedback;
each student fetches it and sees the marks of the CSV. A student cannot open the formgrader,
another student's server or files, nor the exchange's inbound folder (HTTP and filesystem). The
hub is started and stopped here, on free loopback ports, and leaves no process behind.

The non-browser tests below check the class list and the collect step's rows (late, resubmitted,
never submitted, filed under another student's name) on nbgrader's exchange without a hub.
"""
from __future__ import annotations

import csv
import datetime as dt
import html
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest

from . import browser
from .hubserver import HubServer
from .lab import ROOT
from .test_nbgrader_extension import _open_from_menu

sys.path.insert(0, str(ROOT / "tools"))
import hub  # noqa: E402  (tools/hub.py)

from tests.test_grading import ANSWERS, AUTO, FULL, ZERO, submission  # noqa: E402

A = "assignment2"
COURSE_ID = "estimation-for-navigation"
HALF = ("q1_1_answer", "q1_2_answer", "q2_2_answer")  # Q2(3) and Q2(4) left blank: 25 of the 42 auto marks
STUDENTS = {  # username: (answers, expected auto-graded marks)
    "ada": (dict(), FULL),
    "ben": (dict(blank=True, answers={k: ANSWERS[k] for k in HALF}), {**ZERO, "Q1(1)": 10, "Q1(2)": 5, "Q2(2)": 10}),
    "cai": (dict(blank=True), ZERO),
}
ABSENT = "dan"  # on the class list, never logs in
INSTRUCTOR = "ines"


def _hub_unavailable() -> str | None:
    if not (hasattr(os, "geteuid") and os.geteuid() == 0 and sys.platform.startswith("linux")):
        return "the hub test runs students under their own uids: it needs root on Linux"
    if shutil.which("npm") is None:
        return "Node.js (npm) is not installed: the hub's proxy comes from npm"
    if shutil.which("bwrap") is None:
        from grade import ensure_sandbox  # the grader's installer: apt-get under CI=true, else the command

        if ensure_sandbox(install=browser.in_ci()):
            return "bubblewrap is not installed (apt-get install bubblewrap)"
    return browser.unavailable_reason()


@pytest.fixture(scope="module")
def course_hub():
    why = _hub_unavailable()
    if why:
        if browser.in_ci():
            pytest.fail(f"CI=true but the hub test cannot run: {why}")
        pytest.skip(why)
    members = [(u, u.title(), "student") for u in (*STUDENTS, ABSENT)] + [(INSTRUCTOR, "Ines", "instructor")]
    server = HubServer(members).start()
    yield server
    left = server.stop()
    log = server.log()
    server.cleanup()
    assert not left, f"processes left behind by the hub: {left}\n{log}"


# --- what a user does in the browser ------------------------------------------------------------

def _login(chromium_browser, hub_server: HubServer, username: str):
    context = chromium_browser.new_context(viewport={"width": 1280, "height": 900})
    page = browser.new_page(context)
    page.goto(f"{hub_server.url}/hub/login")
    page.fill("#username_input", username)
    page.fill("#password_input", hub_server.passwords()[username])
    page.click("#login_submit")
    return context, page


def _wait_lab(page, username: str, hub_server: HubServer) -> None:
    page.wait_for_url(re.compile(rf"/user/{username}/lab"), timeout=150_000)
    page.wait_for_selector(".lm-MenuBar-itemLabel >> text=Nbgrader", timeout=240_000)  # a loaded machine is slow


def _assignments_panel(page):
    _open_from_menu(page, "nbgrader:open-assignment-list")
    panel = page.locator(".lm-DockPanel-widget:not(.lm-mod-hidden)", has_text="Released assignments")
    panel.wait_for(timeout=30_000)
    return panel


def _click_in_list(panel, list_id: str, button: str) -> None:
    row = panel.locator(f"#{list_id} .list_item", has_text=A).first
    row.wait_for(timeout=60_000)
    row.get_by_role("button", name=button, exact=True).click()


def _api(context, page, username: str, method: str, path: str, body=None):
    """The student's own Jupyter REST call, with the browser's cookies and XSRF token."""
    xsrf = next(c["value"] for c in context.cookies() if c["name"] == "_xsrf" and c["path"].startswith(f"/user/{username}"))
    url = f"{page.url.split('/user/')[0]}/user/{username}/{path}"
    r = context.request.fetch(url, method=method, headers={"X-XSRFToken": xsrf, "Content-Type": "application/json"},
                              data=None if body is None else json.dumps(body), max_redirects=0)
    return r


def _feedback_marks(text: str) -> dict[str, float]:
    """Marks per part as the feedback page shows them (tools/grading_feedback.py's table: a row
    '<tr><td>Q1(1)</td><td>5 / 10</td>...'), named as the CSV names them; parts awaiting hand marking
    have no figure and are left out."""
    return {html.unescape(label): float(mark)
            for label, mark in re.findall(r"<tr><td>([^<]+)</td><td>([\d.]+) / [\d.]+", text)}


# --- the class, end to end ----------------------------------------------------------------------

def test_a_class_on_the_hub(course_hub, chromium_browser, artifacts):
    t0 = time.monotonic()
    course_hub.run("hub", "release", A, "--due", (dt.datetime.now() + dt.timedelta(days=7)).strftime("%Y-%m-%d %H:%M"))
    sessions = {}
    for user in (*STUDENTS, INSTRUCTOR):  # every login first: the servers spawn side by side
        sessions[user] = _login(chromium_browser, course_hub, user)
    try:
        for user, (answers, _) in STUDENTS.items():
            context, page = sessions[user]
            _wait_lab(page, user, course_hub)
            panel = _assignments_panel(page)
            _click_in_list(panel, "released_assignments_list", "Fetch")
            panel.locator("#fetched_assignments_list .list_item", has_text=A).first.wait_for(timeout=60_000)
            r = _api(context, page, user, "GET", f"api/contents/{A}/{A}.ipynb")
            assert r.ok, f"{user} cannot read the fetched notebook: {r.status}"
            fetched = nbformat.from_dict(r.json()["content"])
            answered = submission(**answers)
            assert [c.source for c in fetched.cells] == [c.source for c in submission(blank=True).cells], \
                f"{user}'s fetched notebook is not the released assignment"
            r = _api(context, page, user, "PUT", f"api/contents/{A}/{A}.ipynb",
                     {"type": "notebook", "format": "json", "content": json.loads(nbformat.writes(answered))})
            assert r.ok, f"{user} could not save the answers: {r.status} {r.text()[:300]}"
            _click_in_list(panel, "fetched_assignments_list", "Submit")
            panel.locator("#submitted_assignments_list .list_item", has_text=A).first.wait_for(timeout=60_000)
        ines_context, ines = sessions[INSTRUCTOR]
        _wait_lab(ines, INSTRUCTOR, course_hub)
        r = ines_context.request.get(f"{course_hub.url}/user/{INSTRUCTOR}/formgrader/api/assignments")
        assert r.status == 200 and [a["name"] for a in r.json()] == [A], f"the instructor's formgrader: {r.status}"
        ines.goto(f"{course_hub.url}/user/{INSTRUCTOR}/formgrader/manage_assignments")
        ines.locator("table tr", has_text=A).first.wait_for(timeout=120_000)
        ines.screenshot(path=str(artifacts / "hub-instructor-formgrader.png"))
        t_submitted = time.monotonic()

        # The instructor at the terminal: collect, grade, export, feedback.
        collected = course_hub.run("hub", "collect", A).stdout
        assert f"{ABSENT}: no submission in the exchange" in collected, collected
        course_hub.run("grade", "autograde", A)
        csv_path = course_hub.base / "grades.csv"
        course_hub.run("grade", "export", A, str(csv_path))
        course_hub.run("hub", "feedback", A)
        t_graded = time.monotonic()
        with open(csv_path, newline="", encoding="utf-8-sig") as fh:   # the CSV starts with a BOM (for Excel)
            rows = {r["student_id"]: r for r in csv.DictReader(fh)}
        assert set(rows) == {*STUDENTS, ABSENT}, sorted(rows)
        assert rows[ABSENT]["status"] == "no submission in the exchange", rows[ABSENT]
        head = {k.split(" [")[0]: k for k in next(iter(rows.values()))}

        for user, (_, expected) in STUDENTS.items():
            row = rows[user]
            assert not row["notes"].startswith("late"), row
            csv_marks = {q: float(row[head[q]]) for q in AUTO}
            assert csv_marks == {q: float(expected[q]) for q in AUTO}, f"{user}: CSV {csv_marks}, expected {expected}"
            context, page = sessions[user]
            panel = _assignments_panel(page)
            _click_in_list(panel, "submitted_assignments_list", "Fetch Feedback")
            panel.locator("#submitted_assignments_list", has_text="view feedback").wait_for(timeout=60_000)
            r = _api(context, page, user, "GET", f"api/contents/{A}/feedback?content=1")
            stamp = r.json()["content"][0]["name"]
            page.goto(f"{course_hub.url}/user/{user}/files/{A}/feedback/{stamp}/{A}.html")
            seen = _feedback_marks(page.content())
            page.screenshot(path=str(artifacts / f"hub-feedback-{user}.png"))
            assert {q: seen[q] for q in AUTO} == csv_marks, f"{user} sees {seen}, the CSV says {csv_marks}"

        _student_cannot_reach_others(course_hub, sessions)
    except Exception:
        for user, (_, page) in sessions.items():
            page.screenshot(path=str(artifacts / f"hub-failed-{user}.png"))
        raise
    finally:
        for context, _ in sessions.values():
            context.close()
    print(f"\nhub test: submissions in {t_submitted - t0:.0f} s, grading and feedback in "
          f"{t_graded - t_submitted:.0f} s, all {time.monotonic() - t0:.0f} s")


def _student_cannot_reach_others(course_hub: HubServer, sessions) -> None:
    context, page = sessions["ada"]
    # HTTP: another student's server, the formgrader, paths out of the home folder.
    r = context.request.get(f"{course_hub.url}/user/ben/api/contents")
    assert r.status == 403, f"ada opened ben's server: {r.status} {r.url}"
    for path in ("formgrader", "formgrader/api/assignments"):
        r = context.request.get(f"{course_hub.url}/user/ada/{path}")
        assert r.status == 404, f"ada's /{path}: {r.status} (the formgrader is for instructors only)"
    for path in ("api/contents/..%2Fben", "api/contents/..%2F..%2Fexchange", "files/..%2Fben%2Fexercises",
                 f"files/..%2F..%2Fexchange%2F{COURSE_ID}%2Finbound"):
        r = context.request.get(f"{course_hub.url}/user/ada/{path}", max_redirects=0)
        assert r.status in (403, 404), f"ada's /{path} answered {r.status}"
    # The filesystem, as ada's server runs: her uid, no group.
    inbound = course_hub.root / ".hub" / "exchange" / COURSE_ID / "inbound"
    ben_submission = next(inbound.glob(f"ben+{A}+*"))
    probes = {"ben's home": course_hub.root / ".hub" / "home" / "ben", "the inbound folder": inbound,
              "the solutions": course_hub.root / "solutions", "the submissions": course_hub.root / "submitted",
              "the hub's state": course_hub.root / ".hub" / "state"}
    code = ("import os, sys, json\nout = {}\nfor k, p in json.loads(sys.argv[1]).items():\n"
            "    try:\n        os.listdir(p); out[k] = 'listed'\n    except PermissionError:\n        out[k] = 'denied'\n"
            "print(json.dumps(out))")
    p = course_hub.as_user("ada", code.replace("sys.argv[1]", repr(json.dumps({k: str(v) for k, v in probes.items()}))))
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout) == dict.fromkeys(probes, "denied"), p.stdout
    assert ben_submission.stat().st_uid == course_hub.users()["ben"]["uid"]
    # The probe can read what is hers: the student edition (no solutions) and the fetched assignment.
    own = course_hub.as_user("ada", f"import os; print(*sorted(os.listdir({str(course_hub.root / '.hub' / 'home' / 'ada')!r})))")
    assert own.returncode == 0, own.stderr
    assert {"notebooks", "exercises", A} <= set(own.stdout.split()) and "solutions" not in own.stdout, own.stdout


# --- the class list and the exchange's rows, without a hub --------------------------------------

def test_class_list_errors_name_the_line_and_what_was_expected(tmp_path):
    bad = {"username,role\nAda Lovelace,student\nines,instructor\n": "line 2: username 'Ada Lovelace'",
           "username,role\nada,teacher\nines,instructor\n": "role 'teacher' of ada is neither",
           "username,role\nada,student\nada,student\nines,instructor\n": "line 3: username ada appears twice",
           "username,role\nada,student\n": "no instructor",
           "user,role\nada,student\n": "lacks the column(s) username"}
    for text, message in bad.items():
        path = tmp_path / "class.csv"
        path.write_text(text)
        with pytest.raises(SystemExit, match=re.escape(message)):
            hub.read_class_list(path)
    path.write_text("username,name,role\nada,Ada L,student\nines,,Instructor\n")
    assert hub.read_class_list(path) == [hub.Member("ada", "Ada L", "student"), hub.Member("ines", "ines", "instructor")]


def test_collect_gives_every_student_a_row(tmp_path, capsys):
    """Late, resubmitted, never submitted, and a submission filed under another's name (refused),
    through nbgrader's own exchange as the hub's students submit (no hub needed)."""
    root = tmp_path / "course"
    root.mkdir()
    for name in ("solutions", "exercises", "nbgrader_config.py"):
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(ROOT / name, root / name)
    dirs = hub.HubDirs(root)
    students = {"ada": 61000, "ben": 61001, "cai": 61002, "dan": 61003}
    dirs.state.mkdir(parents=True)
    dirs.users_file.write_text(json.dumps({"users": {
        **{u: {"role": "student", "uid": uid, "name": u.title()} for u, uid in students.items()},
        "ines": {"role": "instructor", "uid": 0, "name": "Ines"}}}))
    due = dt.datetime(2027, 1, 15, 12, 0, tzinfo=dt.timezone.utc)
    assert hub.release(root, A, due.isoformat()) == 0
    inbound = dirs.exchange / COURSE_ID / "inbound"
    nb = nbformat.writes(submission())

    def submit(student, when, owner=None):
        d = inbound / f"{student}+{A}+{when:%Y-%m-%d %H:%M:%S.%f} UTC+x{len(list(inbound.iterdir()))}"
        d.mkdir()
        (d / f"{A}.ipynb").write_text(nb)
        (d / "timestamp.txt").write_text(f"{when:%Y-%m-%d %H:%M:%S.%f} UTC")
        for f in (d, *d.iterdir()):
            os.chown(f, owner if owner is not None else students[student], 0)

    submit("ada", due - dt.timedelta(hours=2))
    submit("ben", due - dt.timedelta(hours=1))
    submit("ben", due + dt.timedelta(hours=3, minutes=5))  # resubmitted, late
    submit("cai", due - dt.timedelta(minutes=30), owner=students["ada"])  # written by ada under cai's name
    assert hub.collect(root, A) == 0
    said = capsys.readouterr().out
    manifest = json.loads((root / "autograded" / f"{A}.collected.json").read_text())
    assert set(manifest) == set(students)
    assert manifest["ada"]["problem"] == "" and manifest["ada"]["notes"] == []
    assert manifest["ben"]["problem"] == ""
    assert manifest["ben"]["notes"][0].startswith("resubmitted: 2 submissions, the latest (2027-01-15 15:05")
    assert manifest["ben"]["notes"][1].startswith("late: submitted 2027-01-15 15:05 UTC, 3 h 5 min after the due time")
    assert manifest["cai"]["problem"] == "no submission in the exchange"
    assert manifest["dan"]["problem"] == "no submission in the exchange"
    assert f"REFUSED cai+{A}+" in said and "written by ada" in said, said
    assert not (root / "submitted" / "cai").exists()
    assert (root / "submitted" / "ben" / A / "timestamp.txt").read_text().startswith("2027-01-15 15:05")
