#!/usr/bin/env python3
"""A whole course on one JupyterHub, from the kit's own files (README.md, "For instructors: a course on a hub").

    python3 course.py hub [--class-list FILE] [--port N]      start the hub (Ctrl-C stops it and every server)
    python3 course.py hub release  assignment2 [--due TIME]   regenerate exercises/, release it to the exchange
    python3 course.py hub collect  assignment2                exchange -> submitted/, one row per student
    python3 course.py grade autograde assignment2             the same trusted grader as for an LMS download
    python3 course.py grade export assignment2 grades.csv
    python3 course.py hub feedback assignment2                feedback HTML, released to the exchange

Users come from a class list (CSV with the columns username, name, role: `student` or `instructor`).
Each gets a password the first time it is seen (written once to .hub/state/passwords.csv, stored only
as a salted hash). Each student's server runs under its own unprivileged uid (when the hub runs as
root) in .hub/home/<username>/ (mode 700), holding the student edition; the instructors' servers run
as the hub's user in the course folder, with the formgrader. nbgrader's exchange is .hub/exchange/.
Everything is installed inside the kit: JupyterHub into .venv (environment-hub.txt), the proxy from
npm into .hub/node/.
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import hashlib
import hmac
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOOLS = Path(__file__).resolve().parent
sys.path[:0] = [str(TOOLS), str(ROOT)]  # grade.py, grading_collect.py; course.py
CHP_VERSION = "5.3.0"
FIRST_STUDENT_UID = 61000
ROLES = ("student", "instructor")
USERNAME = re.compile(r"[a-z][a-z0-9_-]{0,31}")
# What students must never read: the model solutions and everything the grading writes.
INSTRUCTOR_ONLY = ("solutions", "submitted", "autograded", "feedback", "gradebook.db", ".nbgrader.log")


class HubError(SystemExit):
    """A problem the instructor can fix; the message says how."""

    def __init__(self, message: str):
        super().__init__(f"hub: {message}")


# ------------------------------------------------------------------------------------------- folders
@dataclass(frozen=True)
class HubDirs:
    """The hub's folders, all inside the course folder `root`."""

    root: Path

    @property
    def hub(self) -> Path:
        return self.root / ".hub"

    @property
    def state(self) -> Path:          # the hub's database, cookie secret, users and passwords (700)
        return self.hub / "state"

    @property
    def home(self) -> Path:
        return self.hub / "home"

    @property
    def exchange(self) -> Path:
        return self.hub / "exchange"

    @property
    def edition(self) -> Path:        # the student edition every new home starts from
        return self.hub / "edition"

    @property
    def node(self) -> Path:
        return self.hub / "node"

    @property
    def chp(self) -> Path:
        return self.node / "node_modules" / ".bin" / "configurable-http-proxy"

    def config(self, role: str) -> Path:  # JUPYTER_CONFIG_PATH of each role's servers
        return self.hub / "config" / role

    @property
    def users_file(self) -> Path:
        return self.state / "users.json"

    @property
    def passwords_file(self) -> Path:
        return self.state / "passwords.csv"

    @property
    def settings_file(self) -> Path:
        return self.state / "hub.json"


# ------------------------------------------------------------------------------------------- class list
@dataclass(frozen=True)
class Member:
    username: str
    name: str
    role: str


def read_class_list(path: Path) -> list[Member]:
    """The class list: a CSV with a header row `username,name,role` (role: student or instructor)."""
    path = Path(path)
    if not path.is_file():
        raise HubError(f"no class list at {path}: write a CSV with the header `username,name,role` "
                       "and one row per student or instructor (README, \"A course on a hub\")")
    with open(path, newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.DictReader(fh))
        header = [h.strip().lower() for h in (rows[0].keys() if rows else [])]
    if not rows:
        raise HubError(f"{path}: the class list has no rows (expected the header `username,name,role` and one "
                       "row per person)")
    missing = {"username", "role"} - set(header)
    if missing:
        raise HubError(f"{path}: the class list lacks the column(s) {', '.join(sorted(missing))} "
                       f"(its header is `{','.join(header)}`; expected `username,name,role`)")
    members, seen = [], set()
    for i, row in enumerate(rows, start=2):
        row = {(k or "").strip().lower(): (v or "").strip() for k, v in row.items()}
        user, role = row["username"], row["role"].lower()
        if not USERNAME.fullmatch(user):
            raise HubError(f"{path}, line {i}: username {user!r} is not a login name (expected lower-case letters, "
                           "digits, _ or -, starting with a letter, at most 32 characters)")
        if role not in ROLES:
            raise HubError(f"{path}, line {i}: role {row['role']!r} of {user} is neither `student` nor `instructor`")
        if user in seen:
            raise HubError(f"{path}, line {i}: username {user} appears twice")
        seen.add(user)
        members.append(Member(user, row.get("name") or user, role))
    if not any(m.role == "instructor" for m in members):
        raise HubError(f"{path}: the class list has no instructor (give at least one row the role `instructor`)")
    return members


# ------------------------------------------------------------------------------------------- passwords
def password_hash(password: str, salt: str) -> str:
    """scrypt of the password (hex): what users.json stores instead of the password."""
    return hashlib.scrypt(password.encode(), salt=bytes.fromhex(salt), n=2 ** 14, r=8, p=1).hex()


def password_ok(password: str, record: dict) -> bool:
    return hmac.compare_digest(password_hash(password, record["salt"]), record["hash"])


def _private_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(path, 0o600)


def _load_json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


# ------------------------------------------------------------------------------------------- install
def ensure_installed(dirs: HubDirs) -> None:
    """JupyterHub in this Python's environment (environment-hub.txt) and the proxy in .hub/node/."""
    try:
        import jupyterhub
        have = jupyterhub.__version__
    except ImportError:
        have = None
    pins = dict(ln.split("==") for ln in (ROOT / "environment-hub.txt").read_text().splitlines()
                if "==" in ln and not ln.startswith("#"))
    if have != pins["jupyterhub"]:
        print(f"hub: installing {ROOT / 'environment-hub.txt'} into {Path(sys.prefix)}", flush=True)
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "-r", str(ROOT / "environment-hub.txt")],
                       check=True)
    if not dirs.chp.exists() or _chp_version(dirs) != CHP_VERSION:
        npm = shutil.which("npm")
        node = shutil.which("node")
        if not (npm and node):
            raise HubError("the hub's proxy (configurable-http-proxy, from npm) needs Node.js 18 or newer: install it "
                           "(https://nodejs.org, or `apt-get install nodejs npm` on Debian/Ubuntu), then run this again")
        print(f"hub: installing configurable-http-proxy@{CHP_VERSION} into {dirs.node}", flush=True)
        subprocess.run([npm, "install", "--prefix", str(dirs.node), "--no-audit", "--no-fund", "--loglevel=error",
                        f"configurable-http-proxy@{CHP_VERSION}"], check=True)


def _chp_version(dirs: HubDirs) -> str:
    pkg = dirs.node / "node_modules" / "configurable-http-proxy" / "package.json"
    return json.loads(pkg.read_text()).get("version", "") if pkg.exists() else ""


# ------------------------------------------------------------------------------------------- edition
def build_student_edition(root: Path, dest: Path) -> Path:
    """The student edition every student's home starts from (the one place the hub gets it)."""
    try:
        import edition  # tools/edition.py: `course.py edition DIR`, when the kit has it
    except ImportError:
        edition = None
    if edition is not None and hasattr(edition, "build"):
        edition.build(dest, root=root)
        return dest
    # Without it: the lecture notebooks and the released exercises (no solutions, no answer keys).
    dest.mkdir(parents=True, exist_ok=True)
    for folder in ("notebooks", "exercises"):
        shutil.copytree(root / folder, dest / folder, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))
    return dest


# ------------------------------------------------------------------------------------------- prepare
def _isolating() -> bool:
    """Students get their own uid only when the hub runs as root on a POSIX system."""
    return hasattr(os, "geteuid") and os.geteuid() == 0


def protect_instructor_files(root: Path) -> None:
    """Solutions, submissions, grades and feedback: the instructors' alone (students' uids pass the course
    folder on their way to their homes). The folders nbgrader fills later are made now, closed."""
    if not _isolating():
        return
    for name in INSTRUCTOR_ONLY:
        p = root / name
        if "." not in name:
            p.mkdir(exist_ok=True)
        if p.exists():
            os.chmod(p, 0o700 if p.is_dir() else 0o600)


def _unreachable(path: Path) -> Path | None:
    """The first folder on the way to `path` that another user cannot pass (no o+x), or None."""
    for p in [*reversed(path.resolve().parents), path.resolve()]:
        if p.is_dir() and not p.stat().st_mode & 0o001:
            return p
    return None


def _launcher(venv_bin: Path, dirs: HubDirs) -> list[str]:
    """What a student's server starts under, as root, before it drops to the student's uid (setpriv).
    Where the environment's Python sits below a folder closed to other users (say a pyenv in /root),
    bubblewrap shows that folder as an empty one holding only the Python, so the student's uid can run
    it while the rest of the folder stays hidden."""
    import course_lib

    hidden, shown = {}, {}  # folders shown empty, then what is put back inside them (ordered, once each)
    for needed in (Path(sys.base_prefix), Path(sys.prefix), Path(course_lib.__file__).parent, dirs.home):
        blocked = _unreachable(needed)
        if blocked is None:
            continue
        if needed == dirs.home:
            raise HubError(f"students' servers run as unprivileged users and cannot reach their homes in {needed}: "
                           f"{blocked} is closed to other users: keep the course under a folder others may pass "
                           f"(such as /srv or /opt), or chmod o+x {blocked}")
        if shutil.which("bwrap") is None:
            raise HubError(f"students' servers run as unprivileged users and cannot reach {needed}: {blocked} is "
                           "closed to other users. Install bubblewrap (`apt-get install bubblewrap`), which opens "
                           f"only {needed}, or keep the course and its Python under folders others may pass "
                           f"(chmod o+x {blocked})")
        hidden[blocked] = None
        shown[needed.resolve()] = None
    if not hidden:
        return []
    masks = [a for b in hidden for a in ("--tmpfs", str(b))] + [a for p in shown for a in ("--ro-bind", str(p), str(p))]
    # Its own process namespace: when the server stops (or the hub dies) nothing it started lives on.
    return ["bwrap", "--dev-bind", "/", "/", *masks, "--unshare-pid", "--die-with-parent"]


def _chown_tree(path: Path, uid: int) -> None:
    for dirpath, dirnames, filenames in os.walk(path):
        os.chown(dirpath, uid, uid)
        for f in filenames:
            os.chown(os.path.join(dirpath, f), uid, uid, follow_symlinks=False)


def prepare(dirs: HubDirs, members: list[Member], *, port: int, ip: str = "127.0.0.1") -> dict:
    """Create (or update) the hub's folders, users, homes and configuration; return the settings."""
    from course import student_lab_config

    import course_lib  # noqa: F401  (the servers import it: fail here, clearly, if it is missing)

    isolate = _isolating()
    venv_bin = Path(sys.executable).parent
    for d in (dirs.hub, dirs.home, dirs.exchange):
        d.mkdir(parents=True, exist_ok=True)
        os.chmod(d, 0o711)
    # nbgrader's exchange wants its root writable by all (sticky: nobody removes what another made); the
    # course's inbound (733), outbound (755) and feedback (711) folders below it are nbgrader's own.
    os.chmod(dirs.exchange, 0o1777)
    dirs.state.mkdir(parents=True, exist_ok=True)
    os.chmod(dirs.state, 0o700)
    launcher = _launcher(venv_bin, dirs) if isolate else []
    if isolate:
        protect_instructor_files(dirs.root)

    known = _load_json(dirs.users_file).get("users", {})
    users, new_passwords = {}, []
    next_uid = max([FIRST_STUDENT_UID - 1, *(u["uid"] for u in known.values() if u["role"] == "student")]) + 1
    for m in members:
        rec = dict(known.get(m.username, {}))
        if not rec.get("hash"):
            password = secrets.token_urlsafe(9)
            rec["salt"] = secrets.token_hex(16)
            rec["hash"] = password_hash(password, rec["salt"])
            new_passwords.append((m.username, m.role, password))
        if m.role == "student":
            if rec.get("role") != "student" or not rec.get("uid"):
                rec["uid"], next_uid = next_uid, next_uid + 1
            rec["home"] = str(dirs.home / m.username)
        else:
            rec["uid"] = os.getuid() if hasattr(os, "getuid") else 0
            rec["home"] = str(dirs.root)
        rec.update(role=m.role, name=m.name)
        users[m.username] = rec
    _private_write(dirs.users_file, json.dumps({"users": users}, indent=1, sort_keys=True) + "\n")
    if new_passwords:
        old = (dirs.passwords_file.read_text(encoding="utf-8") if dirs.passwords_file.exists()
               else "username,role,password\n")
        _private_write(dirs.passwords_file, old + "".join(f"{u},{r},{p}\n" for u, r, p in new_passwords))
        print(f"hub: {len(new_passwords)} new password(s) written to {dirs.passwords_file} (hand them out; only their "
              "hashes are kept anywhere else)", flush=True)

    # The student edition, once, then a copy in each new student's home (existing homes keep their work).
    if not dirs.edition.exists():
        build_student_edition(dirs.root, dirs.edition)
    for user, rec in users.items():
        if rec["role"] != "student":
            continue
        home = Path(rec["home"])
        if not home.exists():
            shutil.copytree(dirs.edition, home, symlinks=False)
        if isolate:
            _chown_tree(home, rec["uid"])
        os.chmod(home, 0o700)

    course_id = _course_id(dirs.root)
    exchange_config = (f"c = get_config()  # noqa: F821\n"
                       f"c.Exchange.root = {str(dirs.exchange)!r}\n"
                       f"c.CourseDirectory.course_id = {course_id!r}\n")
    student = student_lab_config(dirs.config("student"))
    # Submissions and feedback are filed under the hub's user name (the uid has no name on this system).
    (student / "nbgrader_config.py").write_text(
        "import os\n" + exchange_config + "c.CourseDirectory.student_id = os.environ['JUPYTERHUB_USER']\n")
    instructor = dirs.config("instructor")
    instructor.mkdir(parents=True, exist_ok=True)
    (instructor / "nbgrader_config.py").write_text(exchange_config)
    for d in (student, instructor):
        for p in [d, *d.rglob("*")]:
            os.chmod(p, 0o755 if p.is_dir() else 0o644)

    settings = {"ip": ip, "port": port, "hub_port": _free_port(ip), "proxy_api_port": _free_port(ip),
                "root": str(dirs.root), "venv_bin": str(venv_bin), "isolate": isolate, "launcher": launcher,
                "users_file": str(dirs.users_file), "state": str(dirs.state), "chp": str(dirs.chp),
                "config": {r: str(dirs.config(r)) for r in ROLES}, "course_id": course_id,
                "exchange": str(dirs.exchange)}
    _private_write(dirs.settings_file, json.dumps(settings, indent=1) + "\n")
    return settings


def _course_id(root: Path) -> str:
    from grade import nbgrader_api

    return str(nbgrader_api(root)[1].course_id)


# ------------------------------------------------------------------------------------------- serve
def _free_port(ip: str) -> int:
    import socket

    with socket.socket() as s:
        s.bind((ip, 0))
        return s.getsockname()[1]


def hub_command(dirs: HubDirs) -> tuple[list[str], dict]:
    """The command line and environment that run the hub on the prepared settings."""
    settings = _load_json(dirs.settings_file)
    env = dict(os.environ, COURSE_HUB_SETTINGS=str(dirs.settings_file),
               PATH=settings["venv_bin"] + os.pathsep + os.environ.get("PATH", ""))
    cmd = [sys.executable, "-m", "jupyterhub", "-f", str(TOOLS / "hub_config.py")]
    return cmd, env


def serve(root: Path, class_list: Path, port: int) -> int:
    dirs = HubDirs(root)
    members = read_class_list(class_list)
    ensure_installed(dirs)
    prepare(dirs, members, port=port)
    n_students = sum(m.role == "student" for m in members)
    print(f"hub: {n_students} student(s), {len(members) - n_students} instructor(s) from {class_list}; "
          f"passwords in {dirs.passwords_file}", flush=True)
    if not _isolating():
        print("hub: WARNING: not running as root, so every server runs as this user: students are NOT isolated "
              "from each other (fine for a trial; a course needs root or a real spawner, README)", flush=True)
    print(f"hub: open http://127.0.0.1:{port}/ (Ctrl-C stops the hub and every server)", flush=True)
    cmd, env = hub_command(dirs)
    proc = subprocess.Popen(cmd, cwd=dirs.state, env=env, start_new_session=True, preexec_fn=_die_with_parent)

    def stop(signum, frame):  # the hub stops the proxy and every user's server
        proc.send_signal(signal.SIGTERM)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        stop(None, None)
        try:
            return proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return 130


def _die_with_parent() -> None:
    """Linux: the hub gets SIGTERM if this process dies, and so never outlives the command that started it."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


# ------------------------------------------------------------------------------------------- exchange
def _exchange_api(root: Path):
    """nbgrader's API (the formgrader's) on the course, with the hub's exchange."""
    from grade import nbgrader_api

    api, coursedir = nbgrader_api(root)
    api.config.Exchange.root = str(HubDirs(root).exchange)
    api.config.ExchangeReleaseAssignment.force = True  # a release replaces the previous one
    api.config.ExchangeCollect.check_owner = False     # `collect` checks the owners itself (uid -> student)
    return api, coursedir


def _done(result: dict | None, what: str) -> None:
    """Raise with nbgrader's last error line unless the API call `result` succeeded."""
    if result and result.get("success"):
        return
    text = ((result or {}).get("log") or "") + "\n" + ((result or {}).get("error") or "")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    raise HubError(f"nbgrader's {what} failed: {lines[-1] if lines else 'no reason given'}")


def _save_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n", encoding="utf-8")


def _parse_time(text: str) -> dt.datetime:
    try:
        t = dt.datetime.fromisoformat(text.strip())
    except ValueError:
        raise HubError(f"due time {text!r} is not a date and time (expected e.g. 2027-01-15 23:59, or with a "
                       "time zone: 2027-01-15T23:59+01:00)") from None
    return t if t.tzinfo else t.astimezone()  # a time without a zone is the machine's local time


def release(root: Path, assignment: str, due: str | None = None) -> int:
    """The kit's release (exercises/ regenerated, the gradebook's copy of the tests), then the exchange's."""
    import grade

    rc = grade.release(root, assignment)
    if rc:
        return rc
    if due:
        from nbgrader.api import Gradebook

        when = _parse_time(due).astimezone(dt.timezone.utc).replace(tzinfo=None)
        _, coursedir = grade.nbgrader_api(root)
        with Gradebook(coursedir.db_url, coursedir.course_id) as gb:
            gb.update_or_create_assignment(assignment, duedate=when)
        print(f"hub: {assignment} is due {when:%Y-%m-%d %H:%M} UTC (later submissions are marked late)")
    protect_instructor_files(root)
    api, _ = _exchange_api(root)
    _done(api.release_assignment(assignment), f"release of {assignment} to the exchange")
    print(f"hub: {assignment} released to the exchange: students see it under Assignments -> Released")
    return 0


SUBMISSION = re.compile(r"^(?P<student>[^+]+)\+(?P<assignment>[^+]+)\+(?P<timestamp>[^+]+)(\+.*)?$")


def _submission_time(text: str) -> dt.datetime:
    from nbgrader.utils import parse_utc

    return parse_utc(text)


def collect(root: Path, assignment: str) -> int:
    """Every student of the class list gets one entry in the manifest `export` reads: collected (the
    latest submission; resubmissions and lateness in its notes) or why there is nothing to grade.
    A submission filed under another student's name (its owner's uid says who wrote it) is refused."""
    import grade
    from nbgrader.api import Gradebook, MissingEntry

    dirs = HubDirs(root)
    users = _load_json(dirs.users_file).get("users", {})
    if not users:
        raise HubError(f"no users in {dirs.users_file}: start the hub once with the class list")
    inbound = dirs.exchange / _course_id(root) / "inbound"
    by_student: dict[str, list[tuple[dt.datetime, Path]]] = {}
    refused = []
    for p in sorted(inbound.iterdir()) if inbound.is_dir() else []:
        m = SUBMISSION.match(p.name)
        if not m or m["assignment"] != assignment:
            continue
        sid, owner = m["student"], p.stat().st_uid
        rec = users.get(sid)
        if rec is None or (rec["role"] == "student" and _isolating() and owner != rec["uid"]):
            who = next((u for u, r in users.items() if r["uid"] == owner and r["role"] == "student"), f"uid {owner}")
            refused.append(p)
            print(f"hub: REFUSED {p.name}: filed under {sid} but written by {who}")
            continue
        by_student.setdefault(sid, []).append((_submission_time(m["timestamp"]), p))
    # nbgrader's collect takes the latest submission of each student; refused ones are moved aside first.
    quarantine = dirs.state / "refused" / assignment
    for p in refused:
        quarantine.mkdir(parents=True, exist_ok=True)
        shutil.move(str(p), quarantine / p.name)
    api, coursedir = _exchange_api(root)
    if by_student:
        _done(api.collect(assignment, update=True), f"collect of {assignment} from the exchange")
    with Gradebook(coursedir.db_url, coursedir.course_id) as gb:
        try:
            due = gb.find_assignment(assignment).duedate
        except MissingEntry:
            raise HubError(f"{assignment} is not in the gradebook: run `course.py hub release {assignment}` first") from None
    manifest_path = root / "autograded" / grade.MANIFEST_NAME.format(assignment=assignment)  # what `export` reads
    manifest = _load_json(manifest_path)
    students = [u for u, r in users.items() if r["role"] == "student"]
    for sid in sorted(set(students) | set(by_student)):
        subs = sorted(by_student.get(sid, []))
        entry = {"lms_name": "", "name": users.get(sid, {}).get("name", sid), "student_id": sid,
                 "notebook": None, "problem": "", "notes": [], "download": ""}
        nb = root / "submitted" / sid / assignment / f"{assignment}.ipynb"
        if not subs:
            entry["problem"] = "no submission in the exchange"
        elif not nb.exists():
            entry["problem"] = f"the submission holds no {assignment}.ipynb"
        else:
            from grading_collect import notebook_json_problem

            entry["notebook"] = str(nb)
            entry["problem"] = notebook_json_problem(nb)
            latest = subs[-1][0]
            if len(subs) > 1:
                entry["notes"].append(f"resubmitted: {len(subs)} submissions, the latest "
                                      f"({latest:%Y-%m-%d %H:%M:%S} UTC) graded")
            if due is not None and latest > due:
                entry["notes"].append(f"late: submitted {latest:%Y-%m-%d %H:%M} UTC, {_span(latest - due)} after the "
                                      f"due time ({due:%Y-%m-%d %H:%M} UTC)")
        manifest[sid] = entry
        print(f"hub: {sid}: {entry['problem'] or 'collected'}" + "".join(f"; {n}" for n in entry["notes"]))
    _save_json(manifest_path, manifest)
    protect_instructor_files(root)
    n = sum(1 for s in students if by_student.get(s))
    print(f"hub: {n} of {len(students)} student(s) submitted {assignment}"
          + (f"; {len(refused)} submission(s) refused (moved to {quarantine})" if refused else "")
          + f". Next: `python3 course.py grade autograde {assignment}`")
    return 0


def _span(delta: dt.timedelta) -> str:
    minutes = int(delta.total_seconds() // 60)
    days, rest = divmod(minutes, 24 * 60)
    hours, minutes = divmod(rest, 60)
    parts = [f"{days} d"] * bool(days) + [f"{hours} h"] * bool(hours) + [f"{minutes} min"]
    return " ".join(parts) if minutes or hours or days else "less than a minute"


def generate_feedback(root: Path, assignment: str) -> int:
    """The feedback HTML of every graded submission (the kit's grading step, where it has one)."""
    import grade

    if hasattr(grade, "feedback"):
        return grade.feedback(root, assignment)
    api, _ = _exchange_api(root)
    _done(api.generate_feedback(assignment, force=True), f"feedback of {assignment}")
    return 0


def feedback(root: Path, assignment: str) -> int:
    """Feedback for every graded submission, then released to the exchange for students to fetch."""
    rc = generate_feedback(root, assignment)
    if rc:
        return rc
    # nbgrader's exchange files each feedback under a hash of the submission's secret, and dates it with
    # the submission's time: both come with the submission (feedback written by the kit may lack them).
    for folder in sorted((root / "feedback").glob(f"*/{assignment}")):
        for name in ("timestamp.txt", "submission_secret.txt"):
            src = root / "submitted" / folder.parent.name / assignment / name
            if not (folder / name).exists() and src.exists():
                shutil.copyfile(src, folder / name)
    protect_instructor_files(root)
    api, _ = _exchange_api(root)
    _done(api.release_feedback(assignment), f"release of the feedback of {assignment}")
    n = len(list((root / "feedback").glob(f"*/{assignment}/*.html")))
    print(f"hub: feedback of {n} submission(s) released: students fetch it under Assignments -> Submitted")
    return 0


# ------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="course.py hub", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--root", type=Path, default=ROOT, help=argparse.SUPPRESS)
    if argv and argv[0] in ("release", "collect", "feedback"):
        ap.add_argument("command")
        ap.add_argument("assignment")
        if argv[0] == "release":
            ap.add_argument("--due", help="due time, e.g. '2027-01-15 23:59' (local time unless a zone is given)")
        args = ap.parse_args(argv)
        root = args.root.resolve()
        if args.command == "release":
            return release(root, args.assignment, args.due)
        if args.command == "collect":
            return collect(root, args.assignment)
        return feedback(root, args.assignment)
    ap.add_argument("--class-list", type=Path, default=ROOT / "class-list.csv",
                    help="CSV with the columns username,name,role (default: class-list.csv in the course folder)")
    ap.add_argument("--port", type=int, default=8000, help="the hub's port on 127.0.0.1 (default 8000)")
    args = ap.parse_args(argv)
    if not 0 < args.port < 65536:
        raise HubError(f"--port {args.port} is not a port number (1 to 65535)")
    return serve(args.root.resolve(), args.class_list, args.port)


if __name__ == "__main__":
    sys.exit(main())
