"""The Hong Kong TST recordings of GraphGNSSLib (Wen & Hsu, ICRA 2021): the urban-canyon drive of
2019-04-28 and the static recording of 2020-06-03, in the GraphGNSSLib folder layout."""
from __future__ import annotations

from pathlib import Path

from ..gnss import GnssMeasurements
from .errors import WHERE_TO_GET, DataNotFoundError
from .paths import data_path
from .pipeline import load_rinex

__all__ = ["URBAN_CANYON_DIR", "URBAN_CANYON_FILES", "STATIC_DIR", "PAPER_TABLE", "load_urban_canyon",
           "load_rinex_folder"]

URBAN_CANYON_DIR = ("real", "graphgnsslib", "gps_solution_TST")
"""Folder of the TST drive under the data folder."""
URBAN_CANYON_FILES = {"obs": "COM3_190428_124409.obs", "nav": ("hksc1180.19n", "hksc1180.19b"),
                      "truth": "groundTruth_TST.csv"}
STATIC_DIR = ("real", "graphgnsslib", "gps_solution_TST2")
"""Folder of the static TST2 recording (2020-06-03) under the data folder."""
PAPER_TABLE = {"WLS": dict(mean_m=17.39, std_m=16.01, max_m=94.43),
               "EKF": dict(mean_m=13.61, std_m=15.19, max_m=88.97),
               "FGO": dict(mean_m=9.45, std_m=8.06, max_m=31.94)}
"""Wen & Hsu (ICRA 2021), Table 1: horizontal error of the three estimators on the TST drive [m]."""


def load_urban_canyon(data_dir=None, **kwargs) -> GnssMeasurements:
    """The Hong Kong TST urban-canyon drive of Wen & Hsu (ICRA 2021), 485 epochs with ground truth.

    u-blox M8T GPS L1 + BeiDou B1I at 1 Hz, TOW 46701-47185 of GPS week 2051 (2019-04-28), with
    SPAN-CPT ground truth. `data_dir`: the data folder (holding real/graphgnsslib/...) or the
    gps_solution_TST folder itself; default: :func:`course_lib.datasets.fetch` ($COURSE_DATA_DIR,
    ../shared/data, the user's cache, else a verified download). Keyword arguments go to
    :func:`load_rinex`.
    """
    files = URBAN_CANYON_FILES
    if data_dir is not None and (Path(data_dir) / files["obs"]).is_file():
        folder = Path(data_dir)
    else:
        folder = data_path(*URBAN_CANYON_DIR, data_dir=data_dir)
    for name in (files["obs"], *files["nav"], files["truth"]):
        if not (folder / name).is_file():
            raise DataNotFoundError(f"{name} not found in {folder}. {WHERE_TO_GET}")
    return load_rinex(folder / files["obs"], [folder / n for n in files["nav"]], folder / files["truth"], **kwargs)


def load_rinex_folder(folder, **kwargs) -> GnssMeasurements:
    """A recording in the GraphGNSSLib layout: one folder holding one RINEX observation file
    (``*.obs`` or ``*.??o``), its GPS/BeiDou navigation files (``*.??n``, ``*.??b``, ``*.nav``,
    ``*.rnx``) and a ground-truth CSV (week or TOW, TOW, lat, lon, h). Keyword arguments go to
    :func:`load_rinex`. E.g. ``gps_solution_TST`` (the drive) or ``gps_solution_TST2`` (static)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataNotFoundError(f"folder not found: {folder}. {WHERE_TO_GET}")
    files = sorted(p for p in folder.iterdir() if p.is_file())
    obs = [p for p in files if p.suffix.lower() == ".obs" or (len(p.suffix) == 4 and p.suffix.lower().endswith("o"))]
    nav = [p for p in files if (len(p.suffix) == 4 and p.suffix.lower()[-1] in "nb") or p.suffix.lower() in (".nav", ".rnx")]
    truth = [p for p in files if p.suffix.lower() == ".csv"]
    if len(obs) != 1 or not nav or len(truth) > 1:
        raise DataNotFoundError(f"{folder} should hold one observation file, GPS/BeiDou navigation files and at "
                                f"most one ground-truth CSV; found obs {[p.name for p in obs]}, nav "
                                f"{[p.name for p in nav]}, csv {[p.name for p in truth]}. {WHERE_TO_GET}")
    return load_rinex(obs[0], nav, truth[0] if truth else None, **kwargs)
