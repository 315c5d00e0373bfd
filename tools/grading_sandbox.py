"""The sandbox a submission's kernel runs in: bubblewrap, showing nothing but the submission.

Used by tools/grading_run.py. Under bubblewrap the kernel

- runs as an unprivileged user of its own user namespace (uid and gid 65534, not 0), in its own
  process, IPC, UTS and network namespaces (no network), and dies with the grader;
- sees, read-only, only the release copy of the assignment (its working folder), the interpreter
  (the venv and the Python it was made from), the folder of the `course_lib` package (not the kit
  around it), the system's /usr, and /etc/ld.so.cache; no home, no /root, no other user's files, no
  other file of /etc; /tmp and its home are a private tmpfs;
- may write only into its runtime folder (the connection file, the sockets, the recorded answers);
- has a memory limit (address space), a CPU-time limit and a file-size limit, and every process it
  starts is killed with it (the process namespace ends with its first process).

Without bubblewrap the kit refuses to grade unless told `--no-sandbox`; then the kernel runs in a
throwaway folder, every process carrying the run's token is killed after it, and every row says so.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from jupyter_client.manager import AsyncKernelManager

BWRAP_APT = "apt-get install -y bubblewrap"
SANDBOX_UID = 65534
MEMORY_MB = 2048      # address-space limit of the kernel (numpy, scipy and matplotlib need about 1 GB)
CPU_S = 600           # CPU seconds of the whole kernel (each cell also has the course's wall-time limit)
FILE_MB = 64          # largest file the kernel may write
TOKEN_ENV = "COURSE_GRADING_RUN"
SANDBOX_HOME = "/tmp/home"

_PROBE: dict = {}

LIMITS = ("import os, resource, sys\n"
          "mb, cpu, fmb = (int(a) for a in sys.argv[1:4])\n"
          "resource.setrlimit(resource.RLIMIT_AS, (mb << 20, mb << 20))\n"
          "resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))\n"
          "resource.setrlimit(resource.RLIMIT_FSIZE, (fmb << 20, fmb << 20))\n"
          "resource.setrlimit(resource.RLIMIT_CORE, (0, 0))\n"
          "os.execv(sys.executable, [sys.executable] + sys.argv[4:])\n")
"""Run by the interpreter before the kernel: sets the limits, then becomes the kernel."""


def sandbox_problem() -> str:
    """'' when bubblewrap can sandbox kernels here; otherwise why not, in one line."""
    if "reason" in _PROBE:
        return _PROBE["reason"]
    if not sys.platform.startswith("linux"):
        reason = f"bubblewrap needs Linux ({sys.platform} here)"
    elif shutil.which("bwrap") is None:
        reason = "bubblewrap is not installed"
    else:
        probe = subprocess.run(["bwrap", "--unshare-all", "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID),
                                *_system_binds(), "--proc", "/proc", "--dev", "/dev", "--die-with-parent", "true"],
                               capture_output=True, text=True)
        reason = "" if probe.returncode == 0 else (
            f"bubblewrap cannot create a sandbox here: {probe.stderr.strip()[:200]} (user namespaces disabled?)")
    _PROBE["reason"] = reason
    return reason


def forget_sandbox_probe() -> None:
    """Probe bubblewrap again at the next :func:`sandbox_problem` (after installing it)."""
    _PROBE.clear()


def install_command() -> str:
    """The exact command that installs bubblewrap here (Debian/Ubuntu), or what to read."""
    if not sys.platform.startswith("linux"):
        return "(grading needs Linux: see README, 'Grading on macOS and Windows')"
    sudo = "" if hasattr(os, "geteuid") and os.geteuid() == 0 else "sudo "
    return f"{sudo}{BWRAP_APT}"


def install_bubblewrap() -> bool:
    """apt-get install bubblewrap (Linux, as root); True when a sandbox works afterwards."""
    if not (sys.platform.startswith("linux") and shutil.which("apt-get") and os.geteuid() == 0):
        return False
    print("grade.py: installing bubblewrap: apt-get update; " + BWRAP_APT, flush=True)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.call(["apt-get", "update", "-q"], env=env, stdout=subprocess.DEVNULL)
    subprocess.call(["apt-get", "install", "-y", "-q", "bubblewrap"], env=env, stdout=subprocess.DEVNULL)
    forget_sandbox_probe()
    return not sandbox_problem()


def _system_binds() -> list[str]:
    args = ["--ro-bind", "/usr", "/usr"]
    for top in ("bin", "lib", "lib64", "sbin", "lib32"):
        p = Path("/" + top)
        if p.is_symlink():
            args += ["--symlink", os.readlink(p), str(p)]
        elif p.is_dir():
            args += ["--ro-bind", str(p), str(p)]
    return args + ["--ro-bind-try", "/etc/ld.so.cache", "/etc/ld.so.cache"]


def interpreter_paths() -> list[Path]:
    """The folders the kernel's interpreter needs: the venv and the Python it was made from."""
    paths = {Path(sys.prefix), Path(sys.base_prefix), Path(sys.executable).parent.parent}
    out = []
    for p in paths:
        for q in (Path(os.path.abspath(p)), p.resolve()):
            if q not in out and q.exists() and str(q) not in ("/", "/usr"):
                out.append(q)
    return out


def course_lib_dir() -> Path:
    import course_lib

    return Path(course_lib.__file__).resolve().parent


def bwrap_prefix(work: Path, runtime: Path) -> list[str]:
    """The bubblewrap command a kernel runs under: `work` read-only, `runtime` writable, nothing else."""
    cmd = ["bwrap", "--unshare-all", "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID),
           "--die-with-parent", "--new-session", *_system_binds(), "--proc", "/proc", "--dev", "/dev",
           "--tmpfs", "/tmp", "--dir", SANDBOX_HOME]
    for p in sorted(interpreter_paths(), key=lambda q: len(q.parts)):
        cmd += ["--ro-bind", str(p.resolve()), str(p)]
    lib = course_lib_dir()
    cmd += ["--ro-bind", str(lib), str(lib), "--ro-bind", str(work), str(work), "--bind", str(runtime), str(runtime),
            "--chdir", str(work), "--unsetenv", "JPY_PARENT_PID", "--"]
    return cmd


def kernel_env(work: Path, runtime: Path, answers_env: str, answers: Path, token: str, sandboxed: bool) -> dict:
    """The kernel's whole environment: nothing of the grader's but PATH and the thread settings."""
    home = SANDBOX_HOME if sandboxed else str(work / ".home")
    env = {k: os.environ[k] for k in ("PATH", "LANG", "LC_ALL", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
           if k in os.environ}
    env.update(HOME=home, IPYTHONDIR=f"{home}/.ipython", JUPYTER_CONFIG_DIR=f"{home}/.jupyter",
               JUPYTER_DATA_DIR=f"{home}/.jupyter", JUPYTER_RUNTIME_DIR=str(runtime), MPLCONFIGDIR=f"{home}/.mpl",
               MPLBACKEND="agg", PYTHONDONTWRITEBYTECODE="1", PYTHONNOUSERSITE="1", TMPDIR="/tmp" if sandboxed
               else str(work / ".tmp"), PYTHONPATH=str(course_lib_dir().parent))
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env[answers_env] = str(answers)
    env[TOKEN_ENV] = token
    if not sandboxed:
        for d in (".home", ".tmp"):
            (work / d).mkdir(exist_ok=True)
    return env


class SandboxKernelManager(AsyncKernelManager):
    """A kernel started under a command prefix (bubblewrap) with limits, interrupted by message."""

    prefix: list = []
    limits: tuple = (MEMORY_MB, CPU_S, FILE_MB)

    def format_kernel_cmd(self, extra_arguments=None):
        return list(self.prefix) + [sys.executable, "-c", LIMITS, *map(str, self.limits), "-m", "ipykernel_launcher",
                                    "-f", self.connection_file, "--HistoryManager.hist_file=:memory:"]

    async def interrupt_kernel(self):  # a signal would hit bubblewrap itself; ipykernel obeys this message
        msg = self.session.msg("interrupt_request", content={})
        self._connect_control_socket()
        self.session.send(self._control_socket, msg)

    def kill_group(self):
        proc = getattr(getattr(self, "provisioner", None), "process", None)
        if proc is not None and hasattr(os, "killpg"):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError, OSError):
                pass


def kill_token_holders(token: str) -> int:
    """Kill every process whose environment carries `token` (what a kernel started); their number."""
    needle = f"{TOKEN_ENV}={token}".encode()
    killed = 0
    for p in Path("/proc").glob("[0-9]*"):
        if p.name == str(os.getpid()):
            continue
        try:
            if needle in (p / "environ").read_bytes().split(b"\0"):
                os.kill(int(p.name), signal.SIGKILL)
                killed += 1
        except (OSError, ValueError):
            continue
    return killed


def scratch_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="grade-")).resolve()
