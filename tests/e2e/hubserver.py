"""A real course hub for the tests: `tools/hub.py` over a copy of the course, on free loopback ports.

The copy lives in a folder other users may pass (students' servers run under their own uids), the
hub is started the way `course.py hub` starts it, and `stop` checks that no process of it is left.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from .lab import ROOT, _die_with_parent, _free_port

# what an instructor's course folder holds (the student edition is built from it: the library, the
# environment files and the README included)
COPIED = ("notebooks", "exercises", "solutions", "tools", "course_lib", "course.py", "nbgrader_config.py",
          "environment.txt", "environment-dev.txt", "environment-hub.txt", "pyproject.toml", "README.md")


def _processes_under(folder: Path) -> list[tuple[int, str]]:
    """(pid, command line) of every process whose command line names `folder`."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if str(folder) in cmd:
                found.append((int(d.name), cmd[:200]))
    return found


class HubServer:
    """`python tools/hub.py --class-list FILE --port N` on a copy of the course."""

    def __init__(self, members: list[tuple[str, str, str]]):
        self.base = Path(tempfile.mkdtemp(prefix="course-hub-"))
        os.chmod(self.base, 0o755)  # mkdtemp makes it 700: students' uids could not reach their homes
        self.root = self.base / "course"
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.class_list = self.base / "class-list.csv"
        self.class_list.write_text("username,name,role\n" + "".join(f"{u},{n},{r}\n" for u, n, r in members))
        self.log_path = self.base / "hub.log"
        self.proc: subprocess.Popen | None = None
        self.env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT),
                        PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
        self.env.pop("MPLBACKEND", None)

    # -- the instructor's commands -----------------------------------------------------------
    def run(self, tool: str, *args: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
        """`python tools/<tool>.py ARGS` in the course copy (the instructor at the terminal)."""
        p = subprocess.run([sys.executable, str(self.root / "tools" / f"{tool}.py"), *args], cwd=self.root,
                           env=self.env, capture_output=True, text=True, timeout=timeout_s)
        assert p.returncode == 0, f"{tool}.py {' '.join(args)} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}"
        return p

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self, timeout_s: float = 180) -> "HubServer":
        self.root.mkdir()
        for name in COPIED:
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, self.root / name, ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))
            else:
                shutil.copy2(src, self.root / name)
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, str(self.root / "tools" / "hub.py"), "--class-list",
                                      str(self.class_list), "--port", str(self.port)],
                                     cwd=self.root, env=self.env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True, preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the hub exited with code {self.proc.returncode}:\n{self.log()}")
            try:
                with urllib.request.urlopen(self.url + "/hub/api", timeout=5) as r:
                    json.loads(r.read())
                return self
            except (OSError, ValueError):
                time.sleep(0.5)
        self.stop()
        raise RuntimeError(f"the hub did not answer within {timeout_s} s:\n{self.log()}")

    def stop(self) -> list[tuple[int, str]]:
        """Stop the hub as Ctrl-C would; return the processes that were left (then killed by pid)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self.proc is not None:
            self._log.close()
        left = []
        for _ in range(20):  # servers stopped by the hub may take a moment to go
            left = _processes_under(self.root)
            if not left:
                break
            time.sleep(0.5)
        for pid, _ in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return left

    def cleanup(self) -> None:
        shutil.rmtree(self.base, ignore_errors=True)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-6000:] if self.log_path.exists() else ""

    # -- what the hub made -------------------------------------------------------------------
    def passwords(self) -> dict[str, str]:
        lines = (self.root / ".hub" / "state" / "passwords.csv").read_text().splitlines()[1:]
        return {u: p for u, _, p in (ln.split(",") for ln in lines)}

    def settings(self) -> dict:
        return json.loads((self.root / ".hub" / "state" / "hub.json").read_text())

    def users(self) -> dict:
        return json.loads((self.root / ".hub" / "state" / "users.json").read_text())["users"]

    def as_user(self, username: str, code: str) -> subprocess.CompletedProcess:
        """Run Python `code` as a student's server runs: the same launcher, uid, gid and no other group."""
        uid = self.users()[username]["uid"]
        cmd = [*self.settings()["launcher"], "setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups", "--",
               sys.executable, "-c", code]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)
