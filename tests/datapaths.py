"""Where the real data live, and how tests that need them behave without them.

Imported by tests as `from datapaths import require_data` (not from conftest: notebooks/ has a
conftest.py of its own, and two modules named conftest would shadow each other)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path | None:
    """../shared/data beside the project's root, or $COURSE_DATA_DIR; None when absent."""
    env = os.environ.get("COURSE_DATA_DIR")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


def require_data(*parts: str) -> Path:
    """Path to a file or folder of the shared data; skip (or fail under CI=true) when absent."""
    base = shared_data_dir()
    path = None if base is None else base.joinpath(*parts)
    if path is None or not path.exists():
        where = "../shared/data" + ("/" + "/".join(parts) if parts else "")
        reason = (f"real data not found at {where} (set COURSE_DATA_DIR to the data folder; "
                  "see the README of ../shared/data for their origin)")
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"CI=true but {reason}")
        pytest.skip(reason)
    return path


