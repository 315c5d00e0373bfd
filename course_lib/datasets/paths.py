"""Where the data files are: a folder passed by the caller, else the registry (`fetch`).

:func:`data_path` is what notebooks and tests call with the relative path of a file or folder of
the data layout (``real/graphgnsslib/gps_solution_TST``, ``nist_strd/Misra1a.dat``): without
``data_dir`` it goes through :func:`course_lib.datasets.fetch`, which looks in ``$COURSE_DATA_DIR``,
then ``../shared/data`` beside the kit, then the user's cache, and downloads what is missing.
"""
from __future__ import annotations

from pathlib import Path

from .errors import WHERE_TO_GET, DataNotFoundError
from .fetching import fetch_path

__all__ = ["data_path", "existing_file"]

def data_path(*parts: str, data_dir=None) -> Path:
    """Path of a file or folder of the data layout, or DataNotFoundError saying where to get it.

    With `data_dir` (the data folder itself, holding ``real/``, or the folder that holds the files
    directly) only that folder is looked at. Without it, `parts` name a file or a folder of the
    registry (:data:`course_lib.datasets.REGISTRY`) and :func:`course_lib.datasets.fetch` provides
    it (a folder: every registered file under it, in one place).
    """
    if data_dir is None:
        return fetch_path("/".join(parts))
    base = Path(data_dir)
    tried = []
    for cand in (base.joinpath(*parts), base.joinpath(parts[-1]) if parts else base):
        tried.append(str(cand))
        if cand.exists():
            return cand
    raise DataNotFoundError(f"data not found (looked for {', '.join(dict.fromkeys(tried))}). {WHERE_TO_GET}")


def existing_file(path, what: str) -> Path:
    """`path` as a Path when it is a file, else DataNotFoundError naming `what` it should be."""
    p = Path(path)
    if not p.is_file():
        raise DataNotFoundError(f"{what} file not found: {p}. {WHERE_TO_GET}")
    return p
