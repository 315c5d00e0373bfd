"""Data files by name, verified: local mirrors first, then the user's cache, then a download (pooch).

``fetch("real/graphgnsslib/gps_solution_TST/COM3_190428_124409.obs")`` returns a local path to a
file of :data:`~course_lib.datasets.registry.REGISTRY` whose SHA-256 matches the registry:

1. ``$COURSE_DATA_DIR/<name>``, then ``../shared/data/<name>`` beside the kit: local mirrors, used
   as they are and never written;
2. ``<cache>/<name>``, the user's cache folder (``$COURSE_DATA_CACHE``, default the platform's
   cache folder, e.g. ``~/.cache/course-kit`` on Linux);
3. a download into the cache with a progress bar: from ``$COURSE_DATA_URL/<name>`` when that is
   set (a course's own mirror, laid out as ../shared/data), else from the file's upstream URL
   pinned to a commit. The first download of a source prints its citation and licence.

A file whose hash differs (a damaged mirror, a truncated download, an HTML error page) raises
:class:`DataIntegrityError` naming the file and both hashes; nothing is cached and the next call
retries. Without a network the error says which file, from where, and where to place it by hand.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from .errors import WHERE_TO_GET, DataNotFoundError
from .registry import REGISTRY, SOURCES, upstream_url

__all__ = ["DataIntegrityError", "fetch", "fetch_path", "fetch_all", "cache_dir", "mirror_dirs", "citation",
           "sha256_of"]

KIT_ROOT = Path(__file__).resolve().parents[2]
"""The kit's folder (holding course_lib/); ../shared/data beside it is a local mirror when present."""

_hash_memo: dict[tuple, str] = {}
_announced: set[str] = set()


class DataIntegrityError(DataNotFoundError):
    """A data file's SHA-256 is not the registry's (damaged copy, truncated or wrong download)."""


def cache_dir() -> Path:
    """The user's cache folder for the kit's data: $COURSE_DATA_CACHE, else the platform's cache."""
    env = os.environ.get("COURSE_DATA_CACHE")
    if env:
        return Path(env)
    import pooch
    return Path(pooch.os_cache("course-kit"))


def mirror_dirs() -> list[Path]:
    """Local read-only mirrors, in the order they are tried: $COURSE_DATA_DIR, ../shared/data."""
    dirs = []
    if os.environ.get("COURSE_DATA_DIR"):
        dirs.append(Path(os.environ["COURSE_DATA_DIR"]))
    shared = KIT_ROOT.parent / "shared" / "data"
    if shared.is_dir() and shared not in dirs:
        dirs.append(shared)
    return dirs


def sha256_of(path) -> str:
    """SHA-256 of a file (remembered per path, size and modification time)."""
    p = Path(path)
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _hash_memo:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _hash_memo[key] = h.hexdigest()
    return _hash_memo[key]


def citation(name: str) -> str:
    """Title, citation and licence of the source of a registered file (or of a source key)."""
    src = SOURCES[name] if name in SOURCES else SOURCES[_entry(name)[2]]
    return (f"{src.title}\n  cite: {src.citation}\n  licence: {src.licence}\n"
            f"  from: https://github.com/{src.repository} at commit {src.commit}")


def _entry(name: str):
    if name not in REGISTRY:
        close = [n for n in REGISTRY if n.rsplit("/", 1)[-1] == name.rsplit("/", 1)[-1]]
        hint = f"; did you mean {close[0]!r}?" if close else " (see course_lib.datasets.REGISTRY)"
        raise DataNotFoundError(f"{name!r} is not a data file of the kit's registry{hint}")
    return REGISTRY[name]


def _bad_hash(name: str, where: str, got: str, expected: str) -> DataIntegrityError:
    return DataIntegrityError(
        f"{name}: the file {where} has SHA-256 {got}, the registry expects {expected} (damaged copy, truncated "
        "download or an error page instead of the file). Nothing was cached; fix or delete that copy and "
        "call again to retry.")


def _from_mirror(name: str) -> Path | None:
    sha = REGISTRY[name][0]
    for d in mirror_dirs():
        p = d / name
        if p.is_file():
            got = sha256_of(p)
            if got != sha:
                raise _bad_hash(name, f"in the mirror {d}", got, sha)
            return p
    return None


def _download_url(name: str) -> str:
    base = os.environ.get("COURSE_DATA_URL", "").strip()
    return base.rstrip("/") + "/" + name if base else upstream_url(name)


def _download(name: str, target: Path, progress: bool) -> Path:
    """Download into a temporary folder, verify, then move into the cache (nothing kept on failure)."""
    import pooch
    import requests

    sha, size, source, _ = REGISTRY[name]
    url = _download_url(name)
    with tempfile.TemporaryDirectory(prefix="course-data-") as tmp:
        try:
            got_path = pooch.retrieve(url, known_hash=None, fname=target.name, path=tmp, progressbar=progress,
                                      downloader=pooch.HTTPDownloader(progressbar=progress, timeout=30))
        except (requests.exceptions.RequestException, OSError) as exc:
            raise DataNotFoundError(
                f"{name}: could not download it from {url} ({type(exc).__name__}: {exc}). Offline? Place the "
                f"file by hand at {target} (or in a folder named by COURSE_DATA_DIR, as <folder>/{name}); its "
                f"SHA-256 must be {sha} ({size:,} bytes). {WHERE_TO_GET}") from None
        got = sha256_of(got_path)
        if got != sha:
            raise _bad_hash(name, f"downloaded from {url}", got, sha)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(got_path, target.with_name(target.name + ".part"))
        target.with_name(target.name + ".part").replace(target)
    if source not in _announced:
        _announced.add(source)
        print(f"Downloaded {name}. Please cite:\n{citation(name)}", file=sys.stderr, flush=True)
    return target


def _into_cache(name: str, progress: bool) -> Path:
    """The cached copy of `name` (copied from a mirror or downloaded when absent or damaged)."""
    sha = REGISTRY[name][0]
    target = cache_dir() / name
    if target.is_file():
        if sha256_of(target) == sha:
            return target
        target.unlink()  # a damaged cache entry is ours to replace
    src = _from_mirror(name)
    if src is not None:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(target.name + ".part")
        shutil.copyfile(src, tmp)
        tmp.replace(target)
        return target
    return _download(name, target, progress)


def fetch(name: str, *, progress: bool = True) -> Path:
    """Local path of the registered data file `name` (its relative path in the data layout),
    verified against its SHA-256: from a mirror, the cache, or downloaded on first use."""
    _entry(name)
    found = _from_mirror(name)
    return found if found is not None else _into_cache(name, progress)


def fetch_path(rel: str, *, progress: bool = True) -> Path:
    """A registered file, or a folder of the layout with every registered file under it in one
    place (a mirror holding them all, else the cache); "" is the whole data folder."""
    rel = rel.strip("/")
    if rel in REGISTRY:
        return fetch(rel, progress=progress)
    names = [n for n in REGISTRY if not rel or n.startswith(rel + "/")]
    if not names:
        raise DataNotFoundError(f"{rel!r} is neither a file nor a folder of the kit's data registry. {WHERE_TO_GET}")
    for d in mirror_dirs():
        if all((d / n).is_file() for n in names):
            for n in names:
                got = sha256_of(d / n)
                if got != REGISTRY[n][0]:
                    raise _bad_hash(n, f"in the mirror {d}", got, REGISTRY[n][0])
            return d / rel if rel else d
    for n in names:
        _into_cache(n, progress)
    return cache_dir() / rel if rel else cache_dir()


def fetch_all(*, progress: bool = True, out=sys.stdout) -> int:
    """Fetch every registered file (one line, and a progress bar while downloading, per file);
    return the total size in bytes."""
    t0 = time.perf_counter()
    total = 0
    names = sorted(REGISTRY)
    for i, name in enumerate(names, 1):
        path = fetch(name, progress=progress)
        total += path.stat().st_size
        print(f"[{i:2d}/{len(names)}] {time.perf_counter() - t0:6.1f} s  {name}  ({path.stat().st_size:,} bytes, "
              f"SHA-256 ok, {path.parent})", file=out, flush=True)
    print(f"{len(names)} files, {total / 1e6:.1f} MB in total, all verified "
          f"({time.perf_counter() - t0:.1f} s)", file=out, flush=True)
    return total
