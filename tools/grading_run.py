"""Running one submission for grading: normalized, executed in a sandbox, marked outside the kernel.

Used by tools/grade.py (`autograde`) through nbgrader's own autograde (gradebook, autograded/ copy,
feedback), with three of its preprocessors replaced:

- :class:`Normalize` (before nbgrader's sanitizing): identifies every cell of the assignment also when
  its metadata were stripped (by its content), puts back missing check cells after the answer they
  check, and moves written answers typed in a new cell below their graded cell into it.
- :class:`SandboxedExecute` (instead of nbgrader's Execute): runs the notebook in a throwaway folder
  that holds only the release copy, its kernel under bubblewrap (tools/grading_sandbox.py: an
  unprivileged user, nothing of the host but the interpreter and `course_lib`, no network, limits).
  Each cell gets the course's time limit; a cell that ignores the interrupt or kills the kernel costs
  only its own part: the kernel is restarted, the cells before it are run again, and grading goes on.
  An answer cell that raised is reported as such (type, message, line); one that calls the
  `course_lib` function solving its part is flagged for the instructor.
- :class:`KitGrades` (instead of SaveAutoGrades): the hidden part of each check cell only records the
  answer variables to a file; the marks are computed here, in the grading process, with the
  assignment's key (tools/grading_verdicts.py), and written to the gradebook as automatic marks.
  Nothing a cell displays counts, and nothing a submission writes is read as a mark: hand marks are
  those of the ledger (tools/grading_marks.py).
"""
from __future__ import annotations

import asyncio
import copy
import re
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from nbgrader import utils
from nbgrader.preprocessors import NbGraderPreprocessor, SaveAutoGrades

from course_lib.checks_assignment2 import AUTO_PARTS, PART_ANSWERS, Missing, Unreadable, read_recorded_answers
from course_lib.checks_assignment2.record import ANSWERS_ENV
from grading_sandbox import (CPU_S, FILE_MB, MEMORY_MB, SandboxKernelManager, bwrap_prefix, course_lib_dir,
                             kernel_env, kill_token_holders, sandbox_problem, scratch_dir)
from grading_verdicts import ACCEPT_VALUES, Assignment2, load_key

GRACE_S = 5.0          # after the time limit and the interrupt, how long a cell may take to stop
LOCKED_LIMIT_S = 120.0 # the instructor's own (locked) cells: a busy machine must not fail the setup cell
MAX_RESTARTS = 3       # kernel restarts per submission before it is declared ungradable


class GradingFailure(Exception):
    """The submission cannot be graded; the message names the cell and the cause."""


def cell_label(cell, index: int) -> str:
    gid = cell.metadata.get("nbgrader", {}).get("grade_id")
    if gid:
        m = re.fullmatch(r"q(\d+)_(\d+)(_answer)?", gid)
        return f"cell Q{m.group(1)}({m.group(2)})" + (" answer" if m.group(3) else " check") if m else f"cell {gid}"
    return f"cell {index + 1} (a cell the student added)"


# ------------------------------------------------------------------------------------ normalizing
def _first_var(source: str) -> str | None:
    m = re.match(r"\s*([A-Za-z_]\w*)\s*=", source)
    return m.group(1) if m else None


def normalize(nb, release) -> list[str]:
    """Give `nb`'s cells the release's identity (in place); return notes for the instructor."""
    rel = {c.metadata["nbgrader"]["grade_id"]: c for c in release.cells if "nbgrader" in c.metadata}
    order = list(rel)
    ids: list[str | None] = []
    used: set[str] = set()
    for c in nb.cells:
        gid = c.metadata.get("nbgrader", {}).get("grade_id")
        ok = gid in rel and gid not in used and rel[gid].cell_type == c.cell_type
        ids.append(gid if ok else None)
        used |= {gid} if ok else set()
    by_content = 0
    for i, c in enumerate(nb.cells):
        if ids[i]:
            continue
        src = c.source.strip()
        found = None
        for gid in order:
            r = rel[gid]
            if gid in used or r.cell_type != c.cell_type:
                continue
            meta = r.metadata["nbgrader"]
            check = re.search(r'check_assignment2\(\s*"(Q\d\(\d\))"', r.source)
            if src and src == r.source.strip():
                found = gid
            elif check and re.search(r'check_assignment2\(\s*["\']' + re.escape(check.group(1)), src):
                found = gid
            elif meta.get("solution") and c.cell_type == "code" and _first_var(r.source) and re.search(
                    rf"^\s*{_first_var(r.source)}\s*=", src, re.M):
                found = gid
            elif meta.get("solution") and c.cell_type == "markdown" and src.startswith(r.source.split("\n")[0]):
                found = gid
            if found:
                break
        if found:
            ids[i], by_content = found, by_content + 1
            used.add(found)
    notes = []
    if by_content:
        notes.append(f"{by_content} cells had lost their grading metadata (pasted into a new notebook?): "
                     "recognised by their content and graded by their answer variables")
    for i, c in enumerate(nb.cells):
        if ids[i]:
            r = rel[ids[i]]
            c.metadata = copy.deepcopy(dict(r.metadata))
            if r.metadata["nbgrader"].get("locked"):
                c.source = r.source
        elif "nbgrader" in c.metadata:
            del c.metadata["nbgrader"]
    cells = list(zip(ids, nb.cells))
    taken = {c.get("id") for c in nb.cells}
    for k, gid in enumerate(order):
        if gid in used:
            continue
        pos = max([j + 1 for j, (g, _) in enumerate(cells) if g in order[:k]] or [0])
        new = copy.deepcopy(rel[gid])
        if new.get("id") in taken:
            new["id"] = uuid.uuid4().hex[:12]
        cells.insert(pos, (gid, new))
        if rel[gid].metadata["nbgrader"].get("grade"):
            notes.append(f"{cell_label(new, pos)} was missing: put back from the release")
    notes += _move_written_answers(cells, rel)
    nb.cells = [c for _, c in cells if c is not None]
    return notes


def _move_written_answers(cells: list, rel: dict) -> list[str]:
    notes = []
    for k, (gid, cell) in enumerate(cells):
        if gid is None or cell.cell_type != "markdown" or not rel[gid].metadata["nbgrader"].get("solution"):
            continue
        extra = []
        for j in range(k + 1, len(cells)):
            g2, c2 = cells[j]
            if g2 is not None or c2 is None:
                break
            if c2.cell_type == "markdown" and c2.source.strip():
                extra.append(j)
        if not extra:
            continue
        text = "\n\n".join(cells[j][1].source.strip() for j in extra)
        if "YOUR ANSWER HERE" in cell.source:
            cell.source = cell.source.replace("YOUR ANSWER HERE", text)
        else:
            cell.source = cell.source.rstrip() + "\n\n" + text
        for j in extra:
            cells[j] = (None, None)
        notes.append(f"{cell_label(cell, k)}: the written answer was (also) in {len(extra)} new cell(s) below "
                     "it; moved into the graded cell, to be marked by hand")
    return notes


def _error_output(text: str):
    return nbformat.v4.new_output("stream", name="stdout", text=f"[grading] {text}\n")


async def _run(nb, work: Path, runtime: Path, timeout: float, prefix: list, env: dict, limits: tuple) -> list[str]:
    """Execute the code cells of `nb` in order (outputs stored in place); return the events noted."""
    events: list[str] = []
    code = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]

    def limit(cell) -> float:  # the course's limit for student code; the locked cells are the instructor's
        return max(timeout, LOCKED_LIMIT_S) if cell.metadata.get("nbgrader", {}).get("locked") else timeout

    done: list[int] = []
    restarts = 0
    pos = 0
    while pos < len(code):
        km = SandboxKernelManager(kernel_name="python3", transport="ipc" if prefix else "tcp",
                                  ip=str(runtime / "kernel") if prefix else "127.0.0.1",
                                  connection_file=str(runtime / "kernel.json"))
        km.prefix, km.limits = prefix, limits
        client = NotebookClient(nb, km=km, timeout_func=lambda cell: int(limit(cell)), interrupt_on_timeout=True,
                                allow_errors=True, startup_timeout=60, iopub_timeout=4, kernel_name="python3")
        try:
            log = open(runtime.parent / "kernel.log", "ab")
            async with client.async_setup_kernel(cwd=str(work), env=env, stdout=log, stderr=log,
                                                  stdin=subprocess.DEVNULL):
                for i in done:  # replay after a restart, outputs not kept
                    scratch = copy.deepcopy(nb.cells[i])
                    await asyncio.wait_for(client.async_execute_cell(scratch, i), limit(scratch) + GRACE_S)
                while pos < len(code):
                    i = code[pos]
                    cell = nb.cells[i]
                    t0 = time.monotonic()
                    try:
                        await asyncio.wait_for(client.async_execute_cell(cell, i), limit(cell) + GRACE_S)
                    except Exception:
                        alive = await km.is_alive()
                        why = (f"ran past the {limit(cell):g} s time limit and ignored the interrupt (a loop that "
                               "catches KeyboardInterrupt?)" if alive else
                               "killed the kernel (os._exit, a crash or memory exhausted)")
                        cell.outputs.append(_error_output(f"this cell {why}; the kernel was restarted"))
                        events.append(f"{cell_label(cell, i)} {why}: its part gets no marks; the kernel was "
                                      "restarted, the cells before it were run again, and the rest was graded")
                        pos += 1
                        break
                    if time.monotonic() - t0 >= limit(cell):
                        events.append(f"{cell_label(cell, i)} stopped at the {limit(cell):g} s time limit")
                    done.append(i)
                    pos += 1
        except GradingFailure:
            raise
        except Exception as exc:
            if not done and pos == 0:
                said = (runtime.parent / "kernel.log").read_text(errors="replace").strip().splitlines()
                raise GradingFailure(f"the kernel did not start: {type(exc).__name__}: {exc}"[:200]
                                     + (f" (kernel: {said[-1][:200]})" if said else "")) from None
            events.append(f"the kernel failed while re-running earlier cells ({type(exc).__name__})")
        finally:
            log.close()
            try:
                await km.shutdown_kernel(now=True)
            except Exception:
                pass
            km.kill_group()
        if pos < len(code):
            restarts += 1
            if restarts > MAX_RESTARTS:
                i = code[pos - 1]
                raise GradingFailure(f"{cell_label(nb.cells[i], i)}: the kernel had to be restarted more than "
                                     f"{MAX_RESTARTS} times (cells that kill the kernel or ignore interrupts)")
    return events


# ------------------------------------------------------------------------------ what a cell did
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def crash_of(cell) -> str:
    """'NameError: name 'K' is not defined, line 3' when the cell raised (not a time-limit interrupt)."""
    for out in cell.get("outputs", []):
        if out.get("output_type") != "error" or out.get("ename") == "KeyboardInterrupt":
            continue
        tb = ANSI.sub("", "\n".join(out.get("traceback", [])))
        lines = re.findall(r"(?:Cell In\[\d+\]|<ipython-input-\d+-\w+>|line) ?,? line (\d+)|Cell In\[\d+\], line (\d+)", tb)
        found = [a or b for a, b in lines]
        if not found:
            found = re.findall(r"^-*> ?(\d+)", tb, re.M)
        where = f", line {found[-1]}" if found else ""
        return f"{out.get('ename', 'Error')}: {ANSI.sub('', str(out.get('evalue', '')))[:200]}{where}"
    return ""


def solver_calls(source: str, names) -> list[str]:
    """The course_lib functions among `names` that an answer cell calls (camera.x(...), or x imported)."""
    found = []
    for n in names:
        if re.search(rf"\.{n}\s*\(", source) or (
                re.search(rf"from\s+course_lib[\w.]*\s+import[^\n]*\b{n}\b", source)
                and re.search(rf"(?<![\w.]){n}\s*\(", source)):
            found.append(n)
    return found


# ------------------------------------------------------------------------------ nbgrader glue
class Session:
    """What the preprocessors of one autograde run share: settings, the key, per-student results."""

    current: "Session | None" = None

    def __init__(self, root: Path, assignment: str, release_dir: Path, source_dir: Path, *, timeout: float,
                 sandbox: bool = True, limits: tuple = (MEMORY_MB, CPU_S, FILE_MB), ledger=None):
        self.root, self.assignment, self.release_dir, self.timeout = root, assignment, release_dir, timeout
        self.release = nbformat.read(release_dir / f"{assignment}.ipynb", as_version=4)
        self.key = load_key(source_dir)
        self.grader = Assignment2(self.key)
        self.why_not_sandboxed = sandbox_problem() if sandbox else "sandbox switched off (--no-sandbox)"
        self.limits = limits
        self.ledger = ledger
        kit = course_lib_dir()
        self.kit_files = {p: p.read_bytes() for p in kit.rglob("*.py")}
        self.results: dict = {}
        Session.current = self

    def student(self, sid: str) -> dict:
        return self.results.setdefault(sid, {"notes": [], "marks": {}, "crashes": {}})

    def check_kit(self, sid: str) -> None:
        """Put back any kit file a submission changed (possible only without the sandbox)."""
        for p, data in self.kit_files.items():
            if not p.exists() or p.read_bytes() != data:
                p.write_bytes(data)
                self.student(sid)["notes"].append(f"the submission changed {p.name} of course_lib: restored")


class Normalize(NbGraderPreprocessor):
    def preprocess(self, nb, resources):
        s = Session.current
        s.student(resources["nbgrader"]["student"])["notes"].extend(normalize(nb, s.release))
        return nb, resources


class SandboxedExecute(NbGraderPreprocessor):
    def preprocess(self, nb, resources):
        s = Session.current
        sid = resources["nbgrader"]["student"]
        scratch = scratch_dir()
        work, runtime = scratch / s.assignment, scratch / "runtime"
        token = uuid.uuid4().hex
        try:
            shutil.copytree(s.release_dir, work, ignore=shutil.ignore_patterns("*.ipynb", ".ipynb_checkpoints"))
            runtime.mkdir()
            answers = runtime / "answers.jsonl"
            sandboxed = not s.why_not_sandboxed
            prefix = bwrap_prefix(work, runtime) if sandboxed else []
            env = kernel_env(work, runtime, ANSWERS_ENV, answers, token, sandboxed)
            st = s.student(sid)
            try:
                events = asyncio.run(_run(nb, work, runtime, s.timeout, prefix, env, s.limits))
            except GradingFailure as exc:
                st["failure"] = str(exc)
                raise
            st["notes"].extend(events)
            st["answers"] = read_recorded_answers(answers)
            for c in nb.cells:
                gid = c.metadata.get("nbgrader", {}).get("grade_id", "")
                part = _part_of(gid.removesuffix("_answer")) if gid.endswith("_answer") else None
                if part and c.cell_type == "code":
                    crash = crash_of(c)
                    if crash:
                        st["crashes"][part] = crash
                        st["notes"].append(f"{part} raised {crash}")
                    calls = solver_calls(c.source, getattr(s.key, "SOLVER_CALLS", {}).get(part, ()))
                    if calls:
                        st["notes"].append(f"{part}: the answer cell calls course_lib's {', '.join(calls)}, which "
                                           "solves this part (flagged for the instructor; the marks are not changed)")
        finally:
            killed = kill_token_holders(token)
            if killed and s.why_not_sandboxed:
                s.student(sid)["notes"].append(f"{killed} process(es) the submission left running were killed")
            shutil.rmtree(scratch, ignore_errors=True)
            if s.why_not_sandboxed:  # in the sandbox the kit is read-only: nothing to check
                s.check_kit(sid)
            if s.ledger is not None:  # whatever the submission wrote into the gradebook is undone
                s.ledger.restore_gradebook()
        return nb, resources


def _part_of(grade_id: str) -> str | None:
    m = re.fullmatch(r"q(\d+)_(\d+)", grade_id or "")
    return f"Q{m.group(1)}({m.group(2)})" if m else None


class KitGrades(SaveAutoGrades):
    """Marks from the recorded answers (never from outputs), computed here; hand marks kept as recorded."""

    def preprocess(self, nb, resources):
        s = Session.current
        st = s.student(resources["nbgrader"]["student"])
        locked = [c.source for c in nb.cells if c.metadata.get("nbgrader", {}).get("locked")]
        accept = accept_setting(next((src for src in locked if "_accept" in src), ""))
        answers = st.get("answers", {})
        for part in AUTO_PARTS:
            got = answers.get(part)
            crash = st["crashes"].get(part)
            if got is None:
                why = (f"{part} raised {crash}: no marks" if crash else
                       f"{part}: no answer was recorded (its check cell did not run to the end): no marks")
                st["marks"][part] = (0.0, f"✗ {why}.")
                if not crash:
                    st["notes"].append(why)
                continue
            j = s.grader.verdict(part, got, accept)
            own = PART_ANSWERS[part][0]
            if crash and not j.score:
                j.message = f"✗ {part} raised {crash}: no marks."
            elif crash:
                j.message += f"\n✗ {part}: the answer cell raised {crash}."
            st["marks"][part] = (s.grader.marks(part, j), j.message)
            if isinstance(got.get(own), (Missing, Unreadable)) and not crash:
                st["notes"].append(j.message.splitlines()[-1][2:])
        self._st = st
        return super().preprocess(nb, resources)

    def _add_score(self, cell, resources):
        gid = cell.metadata["nbgrader"]["grade_id"]
        grade = self.gradebook.find_grade(gid, self.notebook_id, self.assignment_id, self.student_id)
        part = _part_of(gid)
        if part in AUTO_PARTS:
            auto, message = self._st["marks"][part]
            cell.outputs = [nbformat.v4.new_output(
                "stream", name="stdout", text=f"[grading, computed outside the notebook] {message}\n")]
        else:  # written answers: 0 when left as released, else marked by hand only
            auto, _ = utils.determine_grade(cell, self.log)
        grade.auto_score = auto
        grade.needs_manual_grade = auto is None and grade.manual_score is None
        self.gradebook.db.commit()


def accept_setting(setup_source: str) -> str:
    """The Q2(2) convention set in the locked setup cell (``_accept = "exact"``); "exact" if none."""
    m = re.search(r"^\s*_accept\s*=\s*['\"](\w+)['\"]", setup_source or "", re.M)
    value = m.group(1) if m else "exact"
    if value not in ACCEPT_VALUES:
        raise ValueError(f"_accept must be one of {ACCEPT_VALUES}, got {value!r}")
    return value
