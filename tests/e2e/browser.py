#!/usr/bin/env python3
"""The browser for the end-to-end tests: Debian's chromium, driven by the `playwright` package.

    python tests/e2e/browser.py --ensure    install chromium (+ fonts) with apt-get where missing

`course.py test` runs `--ensure` before pytest. Where chromium is missing and cannot be installed
(not root, no apt-get, no network) it prints a loud reason and exits 0, so the other tests still run
and the browser tests skip with the same reason; under CI=true it exits 1 instead. Playwright's own
browser download (`playwright install`) is never used: the tests launch the system's chromium.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys

CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
APT_PACKAGES = ("chromium", "fonts-dejavu-core")
# Headless, no sandbox (root in a container), and no traffic to Google's update/sync services.
LAUNCH_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-dev-shm-usage")


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def chromium_path() -> str | None:
    """Path of the system's chromium executable, or None."""
    env = os.environ.get("COURSE_CHROMIUM")
    for p in ((env,) if env else ()) + CHROMIUM_PATHS:
        if p and os.path.isfile(p) and os.access(p, os.X_OK):
            return p
    return None


def unavailable_reason() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the `playwright` Python package is not installed (pip install -r environment.txt)"
    if chromium_path() is None:
        return ("chromium not found at " + " or ".join(CHROMIUM_PATHS) + "; install it with "
                "`sudo apt-get install --no-install-recommends chromium fonts-dejavu-core` "
                "(or set COURSE_CHROMIUM to a chromium executable)")
    return None


def _apt_install() -> str | None:
    """Install chromium with apt-get; return None on success, else the reason it could not."""
    if shutil.which("apt-get") is None:
        return "no apt-get on this system"
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return "not running as root, so apt-get cannot install it"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update", "-q"],
                ["apt-get", "install", "-y", "-q", "--no-install-recommends", *APT_PACKAGES]):
        print("browser.py: " + " ".join(cmd), flush=True)
        rc = subprocess.call(cmd, env=env, stdout=subprocess.DEVNULL)
        if rc != 0:
            return f"`{' '.join(cmd)}` failed with exit code {rc}"
    return None if chromium_path() else "apt-get finished but chromium is still not found"


def ensure() -> int:
    if chromium_path() is None:
        why = _apt_install()
        if why is not None:
            banner = "!" * 78
            print(f"{banner}\nbrowser.py: chromium is missing and could not be installed: {why}.\n"
                  f"  The browser (end-to-end) tests in tests/e2e will "
                  f"{'FAIL (CI=true)' if in_ci() else 'be SKIPPED'}.\n"
                  f"  Fix: {unavailable_reason()}\n{banner}", flush=True)
            return 1 if in_ci() else 0
    reason = unavailable_reason()
    if reason:
        print(f"browser.py: browser tests cannot run: {reason}", flush=True)
        return 1 if in_ci() else 0
    version = subprocess.run([chromium_path(), "--version"], capture_output=True, text=True).stdout.strip()
    print(f"browser.py: browser tests use {chromium_path()} ({version or 'version unknown'})", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ensure", action="store_true", help="install chromium where missing and possible")
    args = ap.parse_args(argv)
    if args.ensure:
        return ensure()
    reason = unavailable_reason()
    print(reason or f"chromium: {chromium_path()}")
    return 0 if reason is None else 1


if __name__ == "__main__":
    sys.exit(main())
