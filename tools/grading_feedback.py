"""One feedback page per student, from the grader's marks and reasons (never from kernel output).

Used by tools/grade.py (`feedback`). The page holds the student's name, each part's mark with the
grader's message (which names the mistake and never the expected value), hand marks where given,
"awaiting hand marking" for written answers not marked yet, the notes about the run, and "not
sandboxed" when the submission was graded without the sandbox. Nothing the student's kernel printed
is copied into it.
"""
from __future__ import annotations

import html
from pathlib import Path

STYLE = ("body{font-family:sans-serif;max-width:52em;margin:2em auto;line-height:1.4}"
         "table{border-collapse:collapse;width:100%}td,th{border:1px solid #ccc;padding:.4em;vertical-align:top}"
         "th{background:#f3f3f3;text-align:left}.warn{background:#fff3cd;padding:.5em}pre{white-space:pre-wrap;margin:0}")


def _mark(p: dict) -> str:
    if p["mark"] is None:
        return "awaiting hand marking"
    text = f"{p['mark']:g} / {p['max']:g}"
    if p.get("hand") is not None:
        text += " (marked by hand)"
    return text


def render(assignment: str, parts: list, row: dict) -> str:
    e = html.escape
    lines = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{e(assignment)}: feedback"
             f"</title><style>{STYLE}</style></head><body>",
             f"<h1>{e(assignment)}: feedback for {e(row['name'])}</h1>"]
    if row["sandbox"].startswith("not sandboxed"):
        lines.append(f"<p class='warn'>This submission was graded {e(row['sandbox'])}.</p>")
    pending = " (written answers awaiting hand marking are not counted yet)" if row["awaiting"] else ""
    lines.append(f"<p><b>Score: {row['total']:g} / {row['max']:g}</b>{e(pending)}</p>")
    lines.append("<table><tr><th>part</th><th>marks</th><th>feedback</th></tr>")
    for label, _top in parts:
        p = row["parts"].get(label)
        if p is None:
            continue
        msg = p["message"] or ("written answer, marked by hand" if p["auto"] is None else "")
        lines.append(f"<tr><td>{e(label)}</td><td>{e(_mark(p))}</td><td><pre>{e(msg)}</pre></td></tr>")
    lines.append("</table>")
    notes = [n for n in row["notes"] if not n.startswith("not sandboxed")]
    if notes:
        lines.append("<h2>Notes on the grading run</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    lines.append("</body></html>\n")
    return "\n".join(lines)


def write_feedback(path: Path, assignment: str, parts: list, row: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(assignment, parts, row), encoding="utf-8")
