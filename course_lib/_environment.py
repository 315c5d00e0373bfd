"""Compare the installed packages with the pins of environment.txt (used by notebook_setup)."""
from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_PIN = re.compile(r"^\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s;#]+)\s*(?:;\s*(.*?))?\s*(?:#.*)?$")


def read_pins(path: Path | None = None) -> dict[str, str]:
    """Return {package: version} for the `name==version` lines of environment.txt that apply here."""
    path = ROOT / "environment.txt" if path is None else Path(path)
    pins: dict[str, str] = {}
    for line in path.read_text().splitlines():
        m = _PIN.match(line)
        if not m:
            continue
        name, version, marker = m.groups()
        if marker and not _marker_applies(marker):
            continue
        pins[name.lower()] = version
    return pins


def _marker_applies(marker: str) -> bool:
    m = re.fullmatch(r'sys_platform\s*(==|!=)\s*"([^"]+)"', marker.strip())
    if not m:
        return True
    op, value = m.groups()
    return (sys.platform == value) == (op == "==")


def environment_report(path: Path | None = None) -> str:
    """One line: 'Environment OK ...' or what is wrong and the exact command that fixes it."""
    from . import __version__

    try:
        pins = read_pins(path)
    except FileNotFoundError:
        return (f"course_lib {__version__}: environment.txt not found beside course_lib; "
                "install the kit with: python3 course.py lab")
    problems = []
    for name, wanted in pins.items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            problems.append(f"{name} is missing (want {wanted})")
            continue
        if have != wanted:
            problems.append(f"{name} {have} is installed, environment.txt wants {wanted}")
    if not problems:
        return f"Environment OK: course_lib {__version__}, Python {sys.version_info.major}.{sys.version_info.minor}, {len(pins)} pinned packages as in environment.txt."
    return ("Environment problem: " + "; ".join(problems)
            + ". Fix: run `python3 course.py lab` from the kit's folder "
            + "(or `pip install -r environment.txt` in this environment), then restart the kernel.")
