"""Hand marks: recorded with their time and origin, and the only manual scores the gradebook keeps.

Used by tools/grade.py. A hand mark comes from the formgrader (found in the gradebook by a sweep run
before grading, export and feedback, when no submission is running) or from `grade.py mark`. Each is
kept in autograded/<assignment>.hand-marks.json with its score, origin, time, and the automatic mark
the part had when it was marked. While submissions run, the gradebook's marks are put back after each
one from a snapshot, so anything a submission writes there is never read as a mark. When a re-grade
changes the automatic mark under a hand mark, the export says "needs review" with both figures.
"""
from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

LEDGER_NAME = "{assignment}.hand-marks.json"
NEEDS_REVIEW = "needs review: the automatic mark changed under a hand mark"


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def db_path(db_url: str) -> Path:
    if not db_url.startswith("sqlite:///"):
        raise SystemExit(f"grade.py: only an sqlite gradebook is supported, not {db_url}")
    return Path(db_url[len("sqlite:///"):])


class Ledger:
    """The hand marks of one assignment: {student: {grade_id: {score, origin, time, auto_at_marking}}}."""

    def __init__(self, root: Path, assignment: str, db_url: str):
        self.path = root / "autograded" / LEDGER_NAME.format(assignment=assignment)
        self.assignment, self.db = assignment, db_path(db_url)
        self.marks: dict = json.loads(self.path.read_text(encoding="utf-8")) if self.path.exists() else {}
        self._snapshot: dict = {}
        self.restore_auto = True  # a parallel worker leaves the other workers' automatic marks alone

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.marks, indent=1, sort_keys=True, ensure_ascii=False) + "\n",
                             encoding="utf-8")

    def _rows(self, con):
        """(grade row id, student, grade_id, manual, extra, auto, needs_manual) of this assignment's grades."""
        return con.execute(
            "SELECT grade.id, submitted_assignment.student_id, base_cell.name, grade.manual_score, "
            "grade.extra_credit, grade.auto_score, grade.needs_manual_grade FROM grade "
            "JOIN submitted_notebook ON grade.notebook_id = submitted_notebook.id "
            "JOIN submitted_assignment ON submitted_notebook.assignment_id = submitted_assignment.id "
            "JOIN assignment ON submitted_assignment.assignment_id = assignment.id "
            "JOIN base_cell ON grade.cell_id = base_cell.id WHERE assignment.name = ?",
            (self.assignment,)).fetchall()

    def _connect(self):
        return sqlite3.connect(self.db, timeout=30)

    def sweep(self) -> list[str]:
        """Take the gradebook's manual scores that the ledger lacks as formgrader marks (time: now); drop
        the ledger's marks that the formgrader removed. Returns what changed, for the log."""
        if not self.db.exists():
            return []
        changed = []
        with self._connect() as con:
            for _, sid, gid, manual, _extra, auto, _ in self._rows(con):
                have = self.marks.get(sid, {}).get(gid)
                if manual is None:
                    if have:
                        del self.marks[sid][gid]
                        changed.append(f"{sid} {gid}: hand mark removed in the formgrader")
                    continue
                if have is None or float(have["score"]) != float(manual):
                    self.marks.setdefault(sid, {})[gid] = dict(score=float(manual), origin="formgrader", time=_now(),
                                                               auto_at_marking=auto)
                    changed.append(f"{sid} {gid}: hand mark {manual:g} (formgrader)")
        self.save()
        return changed

    def record(self, sid: str, gid: str, score: float, origin: str = "grade.py mark") -> None:
        """A hand mark given by command: written to the gradebook and to the ledger."""
        with self._connect() as con:
            rows = [r for r in self._rows(con) if r[1] == sid and r[2] == gid]
            if not rows:
                raise SystemExit(f"grade.py: no graded part {gid} for student {sid} (autograde first)")
            con.execute("UPDATE grade SET manual_score = ?, needs_manual_grade = 0 WHERE id = ?", (score, rows[0][0]))
            self.marks.setdefault(sid, {})[gid] = dict(score=float(score), origin=origin, time=_now(),
                                                       auto_at_marking=rows[0][5])
        self.save()

    def snapshot(self) -> None:
        """Remember every mark of the gradebook (taken when no submission is running)."""
        if not self.db.exists():
            return
        with self._connect() as con:
            self._snapshot = {r[0]: r[3:] for r in self._rows(con)}

    def restore_gradebook(self) -> None:
        """Undo whatever changed the gradebook's marks since the snapshot; hand marks are the ledger's."""
        if not self.db.exists():
            return
        with self._connect() as con:
            for row_id, sid, gid, manual, extra, auto, needs in self._rows(con):
                hand = self.marks.get(sid, {}).get(gid)
                want_manual = None if hand is None else hand["score"]
                if not self.restore_auto:
                    want = (want_manual, extra, auto, needs)
                else:
                    old = self._snapshot.get(row_id)
                    want = (want_manual, old[1] if old else None, old[2] if old else auto, old[3] if old else needs)
                if (manual, extra, auto, needs) != want:
                    con.execute("UPDATE grade SET manual_score = ?, extra_credit = ?, auto_score = ?, "
                                "needs_manual_grade = ? WHERE id = ?", (*want, row_id))

    def hand(self, sid: str, gid: str) -> dict | None:
        return self.marks.get(sid, {}).get(gid)
