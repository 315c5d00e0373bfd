"""The hub's authenticator and spawner for a course on one machine (used by tools/hub_config.py).

A real deployment replaces both in its own JupyterHub configuration (README, "For instructors: a course on a hub"):
the kit needs from a spawner only what these set, namely the student edition in the user's home,
the environment's `jupyterhub-singleuser`, and JUPYTER_CONFIG_PATH pointing at the role's config
(the exchange, and for students the lab without instructor tools).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from jupyterhub.auth import Authenticator
from jupyterhub.spawner import SimpleLocalProcessSpawner
from traitlets import Unicode, default

from hub import password_ok


def _settings() -> dict:
    return json.loads(Path(os.environ["COURSE_HUB_SETTINGS"]).read_text(encoding="utf-8"))


def _users() -> dict:
    return json.loads(Path(_settings()["users_file"]).read_text(encoding="utf-8"))["users"]


class ClassListAuthenticator(Authenticator):
    """Logs in the users of the class list, each with the password the hub gave them (stored hashed)."""

    async def authenticate(self, handler, data):
        record = _users().get(data.get("username", ""))
        if record and password_ok(data.get("password", ""), record):
            return data["username"]
        return None


class CourseSpawner(SimpleLocalProcessSpawner):
    """A local server per user: students under their own uid in their own home (700) with the student
    edition; instructors in the course folder with the formgrader."""

    home_dir_template = Unicode("")

    def _record(self) -> dict:
        return _users()[self.user.name]

    @default("home_dir")
    def _default_home_dir(self):
        return self._record()["home"]

    def make_preexec_fn(self, name):
        home = self._record()["home"]

        def preexec():
            os.umask(0o077)  # what the server writes is its user's alone
            os.chdir(home)

        return preexec

    async def start(self):
        s, rec = _settings(), self._record()
        self.cmd = [str(Path(s["venv_bin"]) / "jupyterhub-singleuser")]
        if s["isolate"] and rec["uid"] != os.getuid():
            # the student's own uid and gid, no other group (setpriv, util-linux)
            self.cmd = [*s["launcher"], "setpriv", f"--reuid={rec['uid']}", f"--regid={rec['uid']}",
                        "--clear-groups", "--", *self.cmd]
        return await super().start()

    async def _signal(self, sig):
        # The whole process group: the server itself, not only the sandbox that started it.
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            return False
        return True

    def user_env(self, env):
        s, rec = _settings(), self._record()
        env.update(USER=self.user.name, HOME=rec["home"], SHELL="/bin/bash",
                   JUPYTER_CONFIG_PATH=s["config"][rec["role"]],
                   PATH=s["venv_bin"] + os.pathsep + env.get("PATH", os.defpath))
        if rec["role"] == "student" and (Path(rec["home"]) / "course_lib").is_dir():
            env["PYTHONPATH"] = rec["home"]  # the student edition's course_lib, not the instructor's
        return env

    def get_args(self):
        args = super().get_args() + [f"--ServerApp.root_dir={self._record()['home']}"]
        if self._record()["uid"] == 0:
            args.append("--allow-root")
        return args
