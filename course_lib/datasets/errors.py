"""The data errors every reader raises, and where to get the files (one place for the wording)."""
from __future__ import annotations

__all__ = ["DataNotFoundError", "WHERE_TO_GET"]

WHERE_TO_GET = ("Get the files with `python3 course.py data` (downloads and verifies every data file "
                "the kit uses), or course_lib.datasets.fetch(name) for one. The Hong Kong TST recording "
                "comes from global_fusion/dataset/ of the GraphGNSSLib repository "
                "(https://github.com/weisongwen/GraphGNSSLib), the smartphone logs from data/unit_test/ "
                "of https://github.com/Stanford-NavLab/gnss_lib_py. Or pass data_dir=..., or set the "
                "environment variable COURSE_DATA_DIR to a folder laid out as the registry's names.")


class DataNotFoundError(FileNotFoundError):
    """A data file or folder is missing (or cannot be downloaded); the message says where to get it."""
