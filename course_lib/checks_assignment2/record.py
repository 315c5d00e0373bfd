"""Recording the answer variables of Assignment 2 for the grader (the grading transport).

The hidden part of each check cell (added by nbgrader at grading, never in the student's version)
calls :func:`record_answers`: it appends the part's answer variables, as numbers and shapes, to the
file named by ``COURSE_ANSWERS_FILE``, which only the grader sets. It writes no marks. The grader reads
the file back with :func:`read_recorded_answers` and computes the marks outside the notebook.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

__all__ = ["ANSWERS_ENV", "PART_ANSWERS", "Missing", "Unreadable", "encode_answer", "decode_answer",
           "record_answers", "read_recorded_answers"]

ANSWERS_ENV = "COURSE_ANSWERS_FILE"
"""Environment variable naming the file :func:`record_answers` appends to (set by the grader only)."""
PART_ANSWERS = {"Q1(1)": ("Z_m",), "Q1(2)": ("Z_max_m",), "Q2(2)": ("uv_undistorted_px",),
                "Q2(3)": ("K", "P_cam_m", "uv_undistorted_px"), "Q2(4)": ("P_new_m", "P_cam_m")}
"""The answer variables each auto-marked part reads (the later ones for follow-through)."""
MAX_NUMBERS = 64


class Missing:
    """An answer variable that was not defined when its check cell ran."""

    def __init__(self, name: str = ""):
        self.name = name


class Unreadable:
    """A recorded answer that is not a number or an array (its type name)."""

    def __init__(self, type_name: str):
        self.type_name = type_name


def encode_answer(value: Any) -> dict:
    """A JSON-able record of one answer: its numbers and shape, or what kind of non-number it is."""
    if value is Ellipsis:
        return {"kind": "ellipsis"}
    if value is None:
        return {"kind": "none"}
    if isinstance(value, Missing):
        return {"kind": "missing"}
    if isinstance(value, (str, bytes)):
        return {"kind": "text", "type": type(value).__name__}
    try:
        arr = np.asarray(value, dtype=float)
        if arr.size > MAX_NUMBERS:
            raise ValueError("too large")
        return {"kind": "numbers", "shape": list(arr.shape),
                "values": [v if math.isfinite(v) else str(v) for v in arr.ravel().tolist()]}
    except Exception:  # any object: only its type name is recorded
        return {"kind": "other", "type": type(value).__name__[:60]}


def decode_answer(name: str, record: Any):
    """The inverse of :func:`encode_answer`; anything malformed becomes :class:`Unreadable`."""
    if not isinstance(record, dict):
        return Unreadable("malformed record")
    kind = record.get("kind")
    simple = {"ellipsis": Ellipsis, "none": None, "missing": Missing(name), "text": "text"}
    if kind in simple:
        return simple[kind]
    if kind == "numbers":
        try:
            values = [float(v) for v in record["values"]]
            if len(values) > MAX_NUMBERS:
                raise ValueError("too large")
            return np.array(values, dtype=float).reshape([int(n) for n in record["shape"]])
        except Exception:
            return Unreadable("malformed record")
    return Unreadable(str(record.get("type", "object"))[:60])


def record_answers(part: str, namespace: dict) -> None:
    """Append the answer variables of `part` (read from `namespace`) to the grader's answers file.

    Does nothing outside grading (no ``COURSE_ANSWERS_FILE``). Only the student's answers are written.
    """
    path = os.environ.get(ANSWERS_ENV)
    if not path or part not in PART_ANSWERS:
        return
    record = {"part": part, "answers": {n: encode_answer(namespace.get(n, Missing(n))) for n in PART_ANSWERS[part]}}
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


def read_recorded_answers(path) -> dict:
    """part -> {name: value} from an answers file (the last record of each part wins; bad lines skipped)."""
    out: dict = {}
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            lines = fh.read(4_000_000).splitlines()
    except OSError:
        return out
    for line in lines:
        try:
            rec = json.loads(line)
            part, answers = rec["part"], rec["answers"]
        except Exception:
            continue
        if part in PART_ANSWERS and isinstance(answers, dict):
            out[part] = {n: decode_answer(n, answers.get(n, {"kind": "missing"})) for n in PART_ANSWERS[part]}
    return out
