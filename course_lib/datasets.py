"""Real GNSS data into the course's one measurement structure (floor 3, data).

Two kinds of recordings become a :class:`course_lib.gnss.GnssMeasurements`, the same arrays that
`course_lib.scenarios` produces, so WLS, the EKF and FGO run unchanged on real and simulated data:

* RINEX 3 observation + navigation files (read with ``georinex``), e.g. the Hong Kong TST
  urban-canyon drive of Wen & Hsu (ICRA 2021): :func:`load_rinex`, :func:`load_urban_canyon`;
* Google Smartphone Decimeter Challenge logs (``device_gnss.csv`` of 2022/2023 and
  ``*_derived.csv`` of 2021), which already carry satellite states and corrections:
  :func:`load_gsdc_device_gnss`, :func:`load_gsdc_derived`.

The RINEX pipeline (derived step by step in notebooks/14_real_urban_canyon.ipynb), per satellite:

1. transmit time  t_tx = t_rx - P / c - dt_sv(t_tx)                          (receiver time tags)
2. broadcast ephemeris -> satellite position, velocity at t_tx in the ECEF frame *of t_tx*
   (IS-GPS-200 Table 20-IV; BeiDou ICD with CGCS2000 constants and the GEO rotation; BDT = GPST - 14 s).
   The Earth rotation during the signal's travel is the Sagnac term of `course_lib.gnss.geometric_range`.
3. satellite clock dt_sv = a0 + a1 (t - t_oc) + a2 (t - t_oc)^2 + F e sqrt(A) sin E - T_GD
4. corrected pseudorange  rho = P + c dt_sv - I_Klobuchar - T_Saastamoinen,
   corrected pseudorange rate  rho_dot = -lambda D + c d(dt_sv)/dt
5. elevation mask (15 deg by default, as in the paper's code), goGPS C/N0-elevation weighting
6. repair of whole-millisecond receiver clock jumps (common to all pseudoranges).

Where the data live: an argument ``data_dir``, else the environment variable ``COURSE_DATA_DIR``,
else ``../shared/data`` beside the project root. Missing files raise :class:`DataNotFoundError`
with a message saying where to get them.
"""
from __future__ import annotations

import csv
import functools
import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import geodesy
from .gnss import BDS, C_MPS, GPS, GnssMeasurements

__all__ = [
    "DataNotFoundError", "data_path", "read_rinex_obs", "read_rinex_nav", "BroadcastEphemeris",
    "satellite_states", "transmit_time", "klobuchar_delay_m", "saastamoinen_delay_m", "gogps_sigma",
    "detect_clock_jumps", "read_tst_ground_truth", "load_rinex", "load_rinex_folder", "load_urban_canyon",
    "load_gsdc_device_gnss", "load_gsdc_derived", "URBAN_CANYON_DIR", "PAPER_TABLE",
]

# ---- constants ------------------------------------------------------------------------------------

MU_GPS_M3PS2 = 3.986005e14
"""WGS-84 gravitational constant used by GPS broadcast ephemerides [m^3/s^2] (IS-GPS-200)."""
OMEGA_E_GPS_RADPS = 7.2921151467e-5
"""Earth rotation rate of the GPS ephemeris algorithm [rad/s]."""
MU_BDS_M3PS2 = 3.986004418e14
"""CGCS2000 gravitational constant (BeiDou ICD) [m^3/s^2]."""
OMEGA_E_BDS_RADPS = 7.2921150e-5
"""CGCS2000 Earth rotation rate (BeiDou ICD) [rad/s]."""
BDT_MINUS_GPST_S = -14.0
"""BeiDou time = GPS time - 14 s (offset of the time scales since 2006-01-01)."""
BDT_WEEK_OFFSET = 1356
"""GPS week number of BDT week 0."""
FREQ_HZ = {GPS: 1575.42e6, BDS: 1561.098e6}
"""Carrier frequency of the signals used: GPS L1 C/A and BeiDou B1I [Hz]."""
SECONDS_PER_WEEK = 604800.0
GEO_PRNS = frozenset((1, 2, 3, 4, 5, 59, 60, 61, 62, 63))
"""BeiDou PRNs of geostationary satellites (need the GEO rotation of the ICD)."""

URBAN_CANYON_DIR = ("real", "graphgnsslib", "gps_solution_TST")
"""Folder of the TST recording under the data folder."""
URBAN_CANYON_FILES = {"obs": "COM3_190428_124409.obs", "nav": ("hksc1180.19n", "hksc1180.19b"),
                      "truth": "groundTruth_TST.csv"}
PAPER_TABLE = {"WLS": dict(mean_m=17.39, std_m=16.01, max_m=94.43),
               "EKF": dict(mean_m=13.61, std_m=15.19, max_m=88.97),
               "FGO": dict(mean_m=9.45, std_m=8.06, max_m=31.94)}
"""Wen & Hsu (ICRA 2021), Table 1: horizontal error of the three estimators on the TST drive [m]."""

_WHERE_TO_GET = ("The Hong Kong TST recording (RINEX obs/nav + ground truth) is public: copy the "
                 "folder global_fusion/dataset/gps_solution_TST/ of the GraphGNSSLib repository "
                 "(https://github.com/weisongwen/GraphGNSSLib) to <data>/real/graphgnsslib/; the "
                 "smartphone logs are in data/unit_test/ of https://github.com/Stanford-NavLab/gnss_lib_py. "
                 "Pass data_dir=... or set the environment variable COURSE_DATA_DIR to <data>.")


class DataNotFoundError(FileNotFoundError):
    """A data file or folder is missing; the message says where to get it."""


# ---- where the data are ---------------------------------------------------------------------------

def _default_data_dirs(data_dir=None) -> list[Path]:
    if data_dir is not None:
        return [Path(data_dir)]
    dirs = []
    if os.environ.get("COURSE_DATA_DIR"):
        dirs.append(Path(os.environ["COURSE_DATA_DIR"]))
    dirs.append(Path(__file__).resolve().parent.parent.parent / "shared" / "data")
    return dirs


def data_path(*parts: str, data_dir=None) -> Path:
    """Path of a file or folder of the data folder, or DataNotFoundError saying where to get it.

    `data_dir` may be the data folder itself (holding ``real/``) or the folder that holds the
    files directly; without it, ``$COURSE_DATA_DIR`` and then ``../shared/data`` are tried.
    """
    tried = []
    for base in _default_data_dirs(data_dir):
        for cand in (base.joinpath(*parts), base.joinpath(parts[-1]) if parts else base):
            tried.append(str(cand))
            if cand.exists():
                return cand
    raise DataNotFoundError(f"data not found (looked for {', '.join(dict.fromkeys(tried))}). {_WHERE_TO_GET}")


def _existing_file(path, what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        raise DataNotFoundError(f"{what} file not found: {p}. {_WHERE_TO_GET}")
    return p


# ---- time ---------------------------------------------------------------------------------------

_GPS_EPOCH = np.datetime64("1980-01-06T00:00:00", "ns")


def _gps_seconds(times) -> np.ndarray:
    """datetime64 array (GPS time scale) -> seconds since the GPS epoch 1980-01-06 [s]."""
    ns = (np.asarray(times, dtype="datetime64[ns]") - _GPS_EPOCH).astype(np.int64)
    return (ns // 1_000_000_000).astype(float) + (ns % 1_000_000_000).astype(float) * 1e-9


# ---- reading RINEX (georinex), cached in memory per process ----------------------------------------

def _file_key(path) -> tuple:
    p = Path(path).resolve()
    st = p.stat()
    return str(p), st.st_size, st.st_mtime_ns


def _georinex():
    try:
        import georinex
    except ImportError as exc:  # pragma: no cover - environment problem
        raise ImportError("reading RINEX needs georinex: pip install -r environment.txt") from exc
    return georinex


def _check_rinex_header(path: Path, kind: str) -> None:
    with open(path, "r", errors="replace") as f:
        head = f.read(100_000)
    if "END OF HEADER" not in head:
        raise ValueError(f"{path.name} is not a RINEX file (no END OF HEADER line)")
    first = head.splitlines()[0] if head else ""
    if "RINEX VERSION" not in first:
        raise ValueError(f"{path.name} is not a RINEX file (first line lacks RINEX VERSION / TYPE)")
    if kind == "obs" and "OBSERVATION" not in first:
        raise ValueError(f"{path.name} is not a RINEX observation file: {first[20:40].strip()!r}")
    if kind == "nav" and "NAV" not in first[20:40].upper() and " N" not in first[20:22]:
        raise ValueError(f"{path.name} is not a RINEX navigation file: {first[20:40].strip()!r}")


_OBS_CODES = ("C1C", "D1C", "S1C", "C2I", "D2I", "S2I", "C1I", "D1I", "S1I")
"""Observation codes read: GPS L1 C/A and BeiDou B1I (RINEX 3.02 names it 1I, 3.03+ 2I)."""


@functools.lru_cache(maxsize=16)
def _read_obs_cached(key: tuple, use: tuple, tlim: tuple | None):
    gr = _georinex()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # xarray FutureWarnings raised inside georinex
        return gr.load(Path(key[0]), use=set(use), tlim=tlim, meas=list(_OBS_CODES))


def read_rinex_obs(path, systems=("G", "C"), tow_range_s=None):
    """RINEX observation file -> one xarray.Dataset per constellation letter ({"G": ds, "C": ds}).

    Read with georinex, one constellation at a time (much faster than a mixed read), optionally
    only the epochs whose GPS time of week lies in `tow_range_s` = (first, last) [s] (plus 2 s).
    Results are cached in memory for the process; do not modify them.
    """
    path = _existing_file(path, "RINEX observation")
    _check_rinex_header(path, "obs")
    tlim = None
    if tow_range_s is not None:
        with open(path) as f:
            first = None
            for line in f:
                if line.startswith(">"):
                    first = line
                    break
        if first is None:
            raise ValueError(f"{path.name} contains no epoch record (truncated file?)")
        from datetime import datetime, timedelta
        t0 = datetime(int(first[2:6]), int(first[7:9]), int(first[10:12]))
        week_start = t0 - timedelta(days=(t0.weekday() + 1) % 7)  # GPS weeks start on Sunday
        tlim = (week_start + timedelta(seconds=float(tow_range_s[0]) - 2.0),
                week_start + timedelta(seconds=float(tow_range_s[1]) + 2.0))
    out = {}
    for s in systems:
        try:
            out[s] = _read_obs_cached(_file_key(path), (s,), tlim)
        except Exception as exc:  # georinex raises assorted errors on damaged files
            raise ValueError(f"could not read RINEX observations of {path.name} "
                             f"(truncated or damaged file?): {type(exc).__name__}: {exc}") from None
    _check_not_truncated(path, out, tlim)
    return out


def _header_time(path: Path, label: str):
    from datetime import datetime
    with open(path, "r", errors="replace") as f:
        for line in f:
            if label in line[60:]:
                v = line[:43].split()
                try:
                    sec = float(v[5])
                    return datetime(int(v[0]), int(v[1]), int(v[2]), int(v[3]), int(v[4]), int(sec))
                except (IndexError, ValueError):
                    return None
            if "END OF HEADER" in line:
                return None
    return None


def _check_not_truncated(path: Path, out: dict, tlim) -> None:
    """A file cut at an epoch boundary reads without error: compare with TIME OF LAST OBS."""
    last_hdr = _header_time(path, "TIME OF LAST OBS")
    if last_hdr is None:
        return
    expected = np.datetime64(last_hdr if tlim is None else min(last_hdr, tlim[1]), "ns")
    if tlim is not None and expected < np.datetime64(tlim[0], "ns"):
        return
    read = [ds.time.values.max() for ds in out.values() if ds.sizes.get("time", 0)]
    last_read = max(read).astype("datetime64[ns]") if read else None
    if last_read is None or last_read < expected - np.timedelta64(10, "s"):
        got = "no epoch" if last_read is None else f"the last epoch read is {str(last_read)[:19]}"
        raise ValueError(f"{path.name} looks truncated: {got}, but its header's TIME OF LAST OBS is "
                         f"{last_hdr.isoformat()} (re-download or re-copy the file)")


def _fill_blank_nav_fields(text: str) -> str:
    """Write 0.0 into blank (spare) fields of RINEX 3 navigation records.

    georinex 1.16.2 drops a whole record when one of its 19-character fields is blank, which is
    how the HKSC BeiDou files write their spare fields. Fields after the last value of a record
    stay blank (they are optional)."""
    lines = text.splitlines()
    out, in_header = [], True
    zero = " 0.000000000000D+00"
    for i, ln in enumerate(lines):
        if in_header:
            out.append(ln)
            in_header = "END OF HEADER" not in ln
            continue
        if ln.startswith("    ") and ln.strip():
            nxt = lines[i + 1] if i + 1 < len(lines) else ""
            last = not nxt.startswith("    ")  # next line starts a new record (or EOF)
            body = ln.ljust(80)
            fields = [body[4 + 19 * k: 23 + 19 * k] for k in range(4)]
            filled = [f.strip() != "" for f in fields]
            keep_to = max((k for k in range(4) if filled[k]), default=-1) if last else 3
            fields = [zero if (not filled[k] and k <= keep_to) else fields[k] for k in range(4)]
            ln = (body[:4] + "".join(fields)).rstrip() if last else body[:4] + "".join(fields)
        out.append(ln)
    return "\n".join(out) + "\n"


_NAV_LINES = {"G": 8, "C": 8, "E": 8, "J": 8, "I": 8, "R": 4, "S": 4}
"""Lines per RINEX 3 navigation record of each constellation."""


def _check_nav_complete(text: str, name: str) -> None:
    """Raise ValueError when the last navigation record is cut short (a truncated file)."""
    body = text.split("END OF HEADER", 1)[-1].splitlines()[1:]
    if _rinex_version(text) >= 3:
        starts = [i for i, ln in enumerate(body) if ln[:1] in _NAV_LINES]
        expected = lambda ln: _NAV_LINES[ln[0]]
    else:  # RINEX 2 GPS navigation: 8 lines per record, continuation lines start with 3 blanks
        if text[20:21] != "N":
            return
        starts = [i for i, ln in enumerate(body) if ln.strip() and not ln.startswith("   ")]
        expected = lambda ln: 8
    if not starts:
        raise ValueError(f"{name} holds no navigation record (truncated file?)")
    last = starts[-1]
    n_lines = len([ln for ln in body[last:] if ln.strip()])
    if n_lines < expected(body[last]):
        raise ValueError(f"{name} looks truncated: its last record ({body[last][:22].strip()}) has "
                         f"{n_lines} of {expected(body[last])} lines (re-download or re-copy the file)")


def _rinex_version(text: str) -> float:
    try:
        return float(text[:9])
    except ValueError:
        return 0.0


@functools.lru_cache(maxsize=16)
def _read_nav_cached(key: tuple, tlim: tuple | None):
    gr = _georinex()
    with open(key[0], "r", errors="replace") as f:
        text = f.read()
    _check_nav_complete(text, Path(key[0]).name)
    if _rinex_version(text) >= 3:
        text = _fill_blank_nav_fields(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nav = gr.rinexnav(io.StringIO(text), tlim=tlim)
    return nav


def _datetime_of_gps_seconds(t_s: float):
    from datetime import datetime, timedelta
    return datetime(1980, 1, 6) + timedelta(seconds=float(t_s))


def read_rinex_nav(path, t_range_gps_s=None):
    """RINEX navigation file -> xarray.Dataset (georinex), cached in memory for the process.

    t_range_gps_s: (first, last) GPS time [s since the GPS epoch]: only records whose t_oc lies
    within 7 h of it are read (the longest validity used is 6 h), which is faster."""
    path = _existing_file(path, "RINEX navigation")
    _check_rinex_header(path, "nav")
    tlim = None
    if t_range_gps_s is not None:
        tlim = (_datetime_of_gps_seconds(np.floor(t_range_gps_s[0] / 3600.0) * 3600.0 - 7 * 3600.0),
                _datetime_of_gps_seconds(np.ceil(t_range_gps_s[1] / 3600.0) * 3600.0 + 7 * 3600.0))
    try:
        return _read_nav_cached(_file_key(path), tlim)
    except ValueError as exc:
        if "truncated" in str(exc):
            raise
        raise ValueError(f"could not read RINEX navigation data of {path.name} "
                         f"(truncated or damaged file?): {exc}") from None
    except Exception as exc:
        raise ValueError(f"could not read RINEX navigation data of {path.name} "
                         f"(truncated or damaged file?): {type(exc).__name__}: {exc}") from None


# ---- broadcast ephemeris ---------------------------------------------------------------------------

_KEPLER = ("sqrtA", "Eccentricity", "Io", "Omega0", "omega", "M0", "DeltaN", "IDOT", "OmegaDot",
           "Cuc", "Cus", "Crc", "Crs", "Cic", "Cis", "Toe", "SVclockBias", "SVclockDrift", "SVclockDriftRate")


@dataclass
class BroadcastEphemeris:
    """Broadcast ephemeris records of GPS and BeiDou satellites, one entry per record.

    Arrays (R,): sv ("G05", "C14"), system (GPS/BDS), prn, toe_s and toc_s (seconds since the
    GPS epoch, in the satellite's own time scale: GPST for GPS, BDT for BeiDou), healthy (bool),
    tgd_s (L1 C/A T_GD for GPS, B1I T_GD1 for BeiDou), and the Keplerian elements of IS-GPS-200
    (dict `kepler` of arrays). `ion_alpha`, `ion_beta`: GPS Klobuchar coefficients from a header.
    """

    sv: np.ndarray
    system: np.ndarray
    prn: np.ndarray
    toe_s: np.ndarray
    toc_s: np.ndarray
    healthy: np.ndarray
    tgd_s: np.ndarray
    kepler: dict
    ion_alpha: np.ndarray | None = None
    ion_beta: np.ndarray | None = None

    @classmethod
    def from_rinex(cls, paths, t_range_gps_s=None) -> "BroadcastEphemeris":
        """Read one or more RINEX navigation files (GPS and/or BeiDou records); optionally only
        the records near the GPS time span t_range_gps_s = (first, last) [s] (see read_rinex_nav)."""
        if isinstance(paths, (str, Path)):
            paths = [paths]
        parts, alpha, beta = [], None, None
        for p in paths:
            nav = read_rinex_nav(p, t_range_gps_s)
            if "ionospheric_corr_GPS" in nav.attrs and alpha is None:
                ion = np.asarray(nav.attrs["ionospheric_corr_GPS"], dtype=float)
                alpha, beta = ion[:4], ion[4:8]
            parts.append(_records_from_nav(nav, Path(p).name))
        if not any(len(pt["sv"]) for pt in parts):
            raise ValueError("no usable GPS or BeiDou ephemeris record in " + ", ".join(str(p) for p in paths))
        cat = {k: np.concatenate([pt[k] for pt in parts]) for k in parts[0] if k != "kepler"}
        kep = {k: np.concatenate([pt["kepler"][k] for pt in parts]) for k in _KEPLER}
        return cls(kepler=kep, ion_alpha=alpha, ion_beta=beta, **cat)

    def select(self, sv: str, t_sys_s: np.ndarray) -> np.ndarray:
        """Index of the record of `sv` with the nearest t_oe to each time (satellite time scale),
        -1 where none is healthy within the validity interval (2 h GPS, 6 h BeiDou, as RTKLIB)."""
        idx = np.flatnonzero((self.sv == sv) & self.healthy)
        t = np.asarray(t_sys_s, dtype=float)
        out = np.full(t.shape, -1, dtype=np.int64)
        if idx.size == 0:
            return out
        d = np.abs(t[:, None] - self.toe_s[idx][None, :])
        best = np.argmin(d, axis=1)
        max_age = 7200.0 if sv[0] == "G" else 21600.0
        ok = d[np.arange(t.size), best] <= max_age
        out[ok] = idx[best[ok]]
        return out


def _records_from_nav(nav, name: str) -> dict:
    """The GPS and BeiDou records of a georinex navigation Dataset as flat arrays (one per record)."""
    sv_all = np.asarray([str(s).split("_")[0] for s in nav.sv.values])  # georinex names a duplicate "C05_1"
    letter = np.asarray([s[0] for s in sv_all])
    toc_all = _gps_seconds(nav.time.values)  # the epoch of a BeiDou record is written in BDT
    get = lambda k: nav[k].values if k in nav else np.full((toc_all.size, sv_all.size), np.nan)
    sqrt_a = get("sqrtA")
    i, j = np.nonzero(np.isfinite(sqrt_a) & (sqrt_a > 0) & np.isin(letter, ["G", "C"])[None, :])
    bds = letter[j] == "C"
    pick = lambda gps_name, bds_name: np.where(bds, get(bds_name)[i, j], get(gps_name)[i, j])
    week = pick("GPSWeek", "BDTWeek") + np.where(bds, BDT_WEEK_OFFSET, 0)
    toe_sow = get("Toe")[i, j]
    toc = toc_all[i]
    toe = week * SECONDS_PER_WEEK + toe_sow
    bad = ~np.isfinite(toe) | (np.abs(toe - toc) > SECONDS_PER_WEEK / 2)  # week number missing or ambiguous
    toe[bad] = (toc + np.mod(toe_sow - toc + SECONDS_PER_WEEK / 2, SECONDS_PER_WEEK) - SECONDS_PER_WEEK / 2)[bad]
    tgd = pick("TGD", "TGD1")
    return {"sv": sv_all[j].astype("<U3"), "system": np.where(bds, BDS, GPS).astype(np.int64),
            "prn": np.asarray([int(s[1:]) for s in sv_all[j]], dtype=np.int64), "toe_s": toe, "toc_s": toc,
            "healthy": pick("health", "SatH1") == 0.0, "tgd_s": np.where(np.isfinite(tgd), tgd, 0.0),
            "kepler": {k: np.asarray(get(k)[i, j], dtype=float) for k in _KEPLER}}


def _orbit(eph: BroadcastEphemeris, rec: np.ndarray, t_sys_s: np.ndarray):
    """Satellite ECEF position [m] (K, 3) and eccentric anomaly E (K,) at satellite-time t."""
    k = {name: v[rec] for name, v in eph.kepler.items()}
    bds = eph.system[rec] == BDS
    mu = np.where(bds, MU_BDS_M3PS2, MU_GPS_M3PS2)
    we = np.where(bds, OMEGA_E_BDS_RADPS, OMEGA_E_GPS_RADPS)
    A = k["sqrtA"] ** 2
    e = k["Eccentricity"]
    tk = t_sys_s - eph.toe_s[rec]
    n = np.sqrt(mu / A ** 3) + k["DeltaN"]
    M = k["M0"] + n * tk
    E = M.copy()
    for _ in range(30):  # Kepler's equation M = E - e sin E by Newton's method
        dE = (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
        E -= dE
        if np.all(np.abs(dE) < 1e-14):
            break
    nu = np.arctan2(np.sqrt(1.0 - e ** 2) * np.sin(E), np.cos(E) - e)
    phi = nu + k["omega"]
    s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
    u = phi + k["Cus"] * s2 + k["Cuc"] * c2
    r = A * (1.0 - e * np.cos(E)) + k["Crs"] * s2 + k["Crc"] * c2
    inc = k["Io"] + k["IDOT"] * tk + k["Cis"] * s2 + k["Cic"] * c2
    xp, yp = r * np.cos(u), r * np.sin(u)
    geo = bds & np.isin(eph.prn[rec], list(GEO_PRNS))
    # MEO/IGSO: Omega = Omega0 + (Omega_dot - omega_e) tk - omega_e toe (toe as seconds of week)
    toe_sow = np.mod(eph.kepler["Toe"][rec], SECONDS_PER_WEEK)
    Om = k["Omega0"] + (k["OmegaDot"] - np.where(geo, 0.0, we)) * tk - we * toe_sow
    cO, sO, ci, si = np.cos(Om), np.sin(Om), np.cos(inc), np.sin(inc)
    pos = np.stack([xp * cO - yp * ci * sO, xp * sO + yp * ci * cO, yp * si], axis=-1)
    if np.any(geo):
        # BeiDou GEO: position in the user-defined inertial frame, then R_Z(omega_e tk) R_X(-5 deg)
        g = np.flatnonzero(geo)
        x, y, z = pos[g, 0], pos[g, 1], pos[g, 2]
        c5, s5 = np.cos(np.radians(-5.0)), np.sin(np.radians(-5.0))
        y1, z1 = c5 * y + s5 * z, -s5 * y + c5 * z
        ang = we[g] * tk[g]
        ca, sa = np.cos(ang), np.sin(ang)
        pos[g, 0], pos[g, 1], pos[g, 2] = ca * x + sa * y1, -sa * x + ca * y1, z1
    return pos, E


def _clock(eph: BroadcastEphemeris, rec: np.ndarray, t_sys_s: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Satellite clock offset [s] for the L1 C/A (GPS) or B1I (BeiDou) signal:
    dt_sv = a0 + a1 dt + a2 dt^2 + F e sqrt(A) sin E - T_GD, F = -2 sqrt(mu) / c^2."""
    k = eph.kepler
    dt = t_sys_s - eph.toc_s[rec]
    mu = np.where(eph.system[rec] == BDS, MU_BDS_M3PS2, MU_GPS_M3PS2)
    F = -2.0 * np.sqrt(mu) / C_MPS ** 2
    rel = F * k["Eccentricity"][rec] * k["sqrtA"][rec] * np.sin(E)
    return (k["SVclockBias"][rec] + k["SVclockDrift"][rec] * dt + k["SVclockDriftRate"][rec] * dt ** 2
            + rel - eph.tgd_s[rec])


def _system_time(sv_system: np.ndarray, t_gps_s: np.ndarray) -> np.ndarray:
    return t_gps_s + np.where(sv_system == BDS, BDT_MINUS_GPST_S, 0.0)


def satellite_states(eph: BroadcastEphemeris, sv, t_gps_s, *, rec=None, dt_fd_s: float = 0.5):
    """Satellite position, velocity and clock from broadcast ephemeris at GPS times `t_gps_s`.

    sv (K,) satellite names ("G05", "C14"); t_gps_s (K,) GPS time [s since the GPS epoch] (BeiDou
    ephemerides are evaluated at t - 14 s, in BDT). Returns pos_ecef_m (K, 3) and vel_ecef_mps
    (K, 3) in the ECEF frame of time t, clock_bias_s (K,) (relativistic term and group delay
    included) and clock_drift_sps (K,); rows without a valid ephemeris are NaN. The velocity and
    clock drift are central differences over +-dt_fd_s (truncation error below 1e-5 m/s).
    """
    sv = np.asarray(sv, dtype=str)
    t = np.asarray(t_gps_s, dtype=float)
    if sv.shape != t.shape:
        raise ValueError(f"sv and t_gps_s must have the same shape, got {sv.shape} and {t.shape}")
    system = np.where(np.char.startswith(sv, "C"), BDS, GPS)
    t_sys = _system_time(system, t)
    if rec is None:
        rec = np.full(t.shape, -1, dtype=np.int64)
        for name in np.unique(sv):
            m = sv == name
            rec[m] = eph.select(name, t_sys[m])
    ok = rec >= 0
    pos = np.full(t.shape + (3,), np.nan)
    vel = np.full(t.shape + (3,), np.nan)
    clk = np.full(t.shape, np.nan)
    drift = np.full(t.shape, np.nan)
    if np.any(ok):
        r, ts = rec[ok], t_sys[ok]
        p0, E0 = _orbit(eph, r, ts)
        pp, Ep = _orbit(eph, r, ts + dt_fd_s)
        pm, Em = _orbit(eph, r, ts - dt_fd_s)
        pos[ok] = p0
        vel[ok] = (pp - pm) / (2 * dt_fd_s)
        clk[ok] = _clock(eph, r, ts, E0)
        drift[ok] = (_clock(eph, r, ts + dt_fd_s, Ep) - _clock(eph, r, ts - dt_fd_s, Em)) / (2 * dt_fd_s)
    return pos, vel, clk, drift


def transmit_time(eph: BroadcastEphemeris, sv, t_rx_gps_s, pr_raw_m):
    """Signal transmit time t_tx = t_rx - P / c - dt_sv(t_tx) [s since the GPS epoch, GPS time].

    t_rx_gps_s: receiver time tags (they include the receiver clock error, and so does P, which
    cancels); two fixed-point passes make the satellite-clock term exact to below 1e-12 s.
    Returns t_tx (K,) and the ephemeris record index of each row (-1: none)."""
    sv = np.asarray(sv, dtype=str)
    t_tx = np.asarray(t_rx_gps_s, dtype=float) - np.asarray(pr_raw_m, dtype=float) / C_MPS
    system = np.where(np.char.startswith(sv, "C"), BDS, GPS)
    rec = np.full(t_tx.shape, -1, dtype=np.int64)
    t_sys = _system_time(system, t_tx)
    for name in np.unique(sv):
        m = sv == name
        rec[m] = eph.select(name, t_sys[m])
    t0 = t_tx.copy()
    for _ in range(2):
        _, _, dts, _ = satellite_states(eph, sv, t_tx, rec=rec)
        t_tx = t0 - np.where(np.isfinite(dts), dts, 0.0)
    return t_tx, rec


# ---- atmosphere -----------------------------------------------------------------------------------

def klobuchar_delay_m(t_gps_s, lat_deg, lon_deg, el_deg, az_deg, alpha, beta) -> np.ndarray:
    """Klobuchar ionospheric delay on GPS L1 [m] (IS-GPS-200, 20.3.3.5.2.5; RTKLIB ionmodel).

    In semicircles: psi = 0.0137 / (E + 0.11) - 0.022, IPP latitude phi_i = phi_u + psi cos A
    (clipped to +-0.416), lambda_i = lambda_u + psi sin A / cos phi_i, geomagnetic latitude
    phi_m = phi_i + 0.064 cos(lambda_i - 1.617); local time t = 43200 lambda_i + t_GPS (mod 1 day);
    slant factor F = 1 + 16 (0.53 - E)^3; amplitude AMP = sum alpha_n phi_m^n (>= 0), period
    PER = sum beta_n phi_m^n (>= 72000 s), x = 2 pi (t - 50400) / PER and
    I = c F [5e-9 + AMP (1 - x^2/2 + x^4/24)] for |x| < 1.57, else c F 5e-9.
    For another frequency f multiply by (f_L1 / f)^2 (BeiDou B1I: 1.0184).
    t_gps_s: GPS time [s] (only the time of week matters); angles in degrees.
    """
    el = np.radians(np.asarray(el_deg, dtype=float)) / np.pi
    az = np.radians(np.asarray(az_deg, dtype=float))
    lat = np.asarray(lat_deg, dtype=float) / 180.0
    lon = np.asarray(lon_deg, dtype=float) / 180.0
    a = np.asarray(alpha, dtype=float)
    b = np.asarray(beta, dtype=float)
    if a.shape != (4,) or b.shape != (4,):
        raise ValueError(f"Klobuchar alpha and beta must have 4 coefficients each, got {a.shape}, {b.shape}")
    psi = 0.0137 / (el + 0.11) - 0.022
    phi = np.clip(lat + psi * np.cos(az), -0.416, 0.416)
    lam = lon + psi * np.sin(az) / np.cos(phi * np.pi)
    phi = phi + 0.064 * np.cos((lam - 1.617) * np.pi)
    tt = 43200.0 * lam + np.mod(np.asarray(t_gps_s, dtype=float), SECONDS_PER_WEEK)
    tt = np.mod(tt, 86400.0)
    f = 1.0 + 16.0 * (0.53 - el) ** 3
    amp = np.maximum(a[0] + phi * (a[1] + phi * (a[2] + phi * a[3])), 0.0)
    per = np.maximum(b[0] + phi * (b[1] + phi * (b[2] + phi * b[3])), 72000.0)
    x = 2.0 * np.pi * (tt - 50400.0) / per
    delay = C_MPS * f * np.where(np.abs(x) < 1.57, 5e-9 + amp * (1.0 + x * x * (-0.5 + x * x / 24.0)), 5e-9)
    return np.where(el > 0, delay, 0.0)


def saastamoinen_delay_m(lat_deg, h_m, el_deg, humidity: float = 0.7) -> np.ndarray:
    """Saastamoinen tropospheric delay [m] with a standard atmosphere (RTKLIB tropmodel).

    p = 1013.25 (1 - 2.2557e-5 h)^5.2568 hPa, T = 15 - 6.5e-3 h + 273.16 K,
    e = 6.108 RH exp((17.15 T - 4684) / (T - 38.45)) hPa, z = 90 deg - el,
    T_d = 0.0022768 p / (1 - 0.00266 cos 2 phi - 0.00028 h / 1000) / cos z   (hydrostatic)
    T_w = 0.002277 (1255 / T + 0.05) e / cos z                                (wet).
    Zero below the horizon or for heights outside [-100, 10000] m; h < 0 is taken as 0.
    """
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    el = np.radians(np.asarray(el_deg, dtype=float))
    valid = (h >= -100.0) & (h <= 1e4) & (el > 0)
    hgt = np.clip(h, 0.0, 1e4)
    pres = 1013.25 * (1.0 - 2.2557e-5 * hgt) ** 5.2568
    temp = 15.0 - 6.5e-3 * hgt + 273.16
    e = 6.108 * humidity * np.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    cz = np.cos(np.pi / 2 - np.where(valid, el, np.pi / 2))
    trph = 0.0022768 * pres / (1.0 - 0.00266 * np.cos(2.0 * lat) - 0.00028 * hgt / 1e3) / cz
    trpw = 0.002277 * (1255.0 / temp + 0.05) * e / cz
    return np.where(valid, trph + trpw, 0.0)


# ---- weighting ------------------------------------------------------------------------------------

def gogps_sigma(el_deg, cn0_dbhz, sigma0: float = 1.0, *, T: float = 50.0, A: float = 30.0,
                a: float = 30.0, F: float = 10.0) -> np.ndarray:
    """C/N0-and-elevation noise model of goGPS (Realini & Reguzzoni 2013), as in GraphGNSSLib.

    Variance factor (cofactor)
        q = 1/sin^2(el) * 10^(-(S - T)/a) * [ (A / 10^(-(F - T)/a) - 1) (S - T) / (F - T) + 1 ]
    with S the C/N0 [dB-Hz], T = 50 dB-Hz the threshold, A = 30 the factor at S = F = 10 dB-Hz and
    a = 30 the slope; sigma = sigma0 sqrt(q): sigma0 at zenith and 50 dB-Hz, growing as the
    elevation and C/N0 drop (30 dB-Hz at 45 deg: 3.3 sigma0). Returns sigma (same unit as sigma0).
    Missing C/N0 (NaN) is taken as the threshold T (elevation weighting only).
    """
    el = np.radians(np.asarray(el_deg, dtype=float))
    S = np.asarray(cn0_dbhz, dtype=float)
    S = np.where(np.isfinite(S), S, T)
    q = (1.0 / np.sin(el) ** 2 * 10.0 ** (-(S - T) / a)
         * ((A / 10.0 ** (-(F - T) / a) - 1.0) * (S - T) / (F - T) + 1.0))
    return sigma0 * np.sqrt(q)


# ---- receiver clock jumps ---------------------------------------------------------------------------

MS_M = C_MPS * 1e-3
"""One millisecond of receiver clock, as a range [m] (299.79 km)."""


def detect_clock_jumps(epoch, sv, pr_m, prr_mps, t_s) -> np.ndarray:
    """Whole-millisecond receiver clock jumps n_k (integer, per epoch) from the pseudoranges.

    Between consecutive epochs, for the satellites seen in both, the pseudorange change minus its
    Doppler prediction, delta_k = (P_k - P_{k-1}) - (t_k - t_{k-1}) (rho_dot_k + rho_dot_{k-1}) / 2,
    is a few metres, except when the receiver steers its clock by whole milliseconds: then every
    satellite shows the same delta_k = n_k c 1 ms. n_k = round(median(delta_k) / (c 1 ms)).
    Where Doppler is missing, the drift is taken from the median of the other satellites.
    Returns n (N,) with n[0] = 0; subtract cumsum(n) c 1 ms from epoch k on to repair.
    """
    epoch = np.asarray(epoch)
    n_ep = int(np.asarray(t_s).shape[0])
    jumps = np.zeros(n_ep, dtype=np.int64)
    slices = np.searchsorted(epoch, np.arange(n_ep + 1))
    prev = None
    for k in range(n_ep):
        sl = slice(slices[k], slices[k + 1])
        cur = {s: (p, r) for s, p, r in zip(sv[sl], pr_m[sl], prr_mps[sl]) if np.isfinite(p)}
        if prev is not None and cur:
            common = [s for s in cur if s in prev[1]]
            if common:
                dt = float(t_s[k] - prev[0])
                dp = np.array([cur[s][0] - prev[1][s][0] for s in common])
                rate = np.array([0.5 * (cur[s][1] + prev[1][s][1]) for s in common])
                good = np.isfinite(rate)
                # without Doppler, the drift of the other satellites stands in (zero if none)
                pred = np.where(good, rate, np.median(rate[good]) if np.any(good) else 0.0) * dt
                delta = dp - pred
                jumps[k] = int(np.round(np.median(delta) / MS_M))
        if cur:
            prev = (t_s[k], cur)
    return jumps


# ---- ground truth ---------------------------------------------------------------------------------

def read_tst_ground_truth(path):
    """GraphGNSSLib ground-truth CSV (no header): week, tow [s], lat [deg], lon [deg], h [m].

    Returns tow_s (M,), lla (M, 3). (In gps_solution_TST2 the first column repeats the TOW.)"""
    path = _existing_file(path, "ground truth")
    rows = []
    with open(path) as f:
        for i, line in enumerate(f):
            if not line.strip():
                continue
            parts = line.strip().split(",")
            if len(parts) < 5:
                raise ValueError(f"{path.name} line {i + 1}: expected 5 columns week,tow,lat,lon,h, got {line!r}")
            rows.append([float(x) for x in parts[1:5]])
    if not rows:
        raise ValueError(f"{path.name} holds no ground-truth row")
    a = np.asarray(rows)
    return a[:, 0], a[:, 1:4]


def _truth_velocity(t_s, pos_ecef_m):
    if t_s.shape[0] < 2:
        return np.full_like(pos_ecef_m, np.nan)
    return np.gradient(pos_ecef_m, t_s, axis=0)


# ---- RINEX -> GnssMeasurements -------------------------------------------------------------------

def _obs_arrays(ds, system: int, letter: str):
    """(times datetime64 (N,), svs (S,), P (N,S), D (N,S), C/N0 (N,S)) of one constellation."""
    code = {GPS: ("C1C", "D1C", "S1C"), BDS: ("C2I", "D2I", "S2I")}[system]
    alt = {GPS: ("C1C", "D1C", "S1C"), BDS: ("C1I", "D1I", "S1I")}[system]  # RINEX 3.02 names B1I "1I"
    names = code if code[0] in ds else alt
    if names[0] not in ds:
        return None
    get = lambda n: ds[n].values if n in ds else np.full(ds[names[0]].shape, np.nan)
    svs = np.asarray([str(s) for s in ds.sv.values])
    keep = np.char.startswith(svs, letter)
    return (ds.time.values, svs[keep], get(names[0])[:, keep], get(names[1])[:, keep], get(names[2])[:, keep])


def load_rinex(obs_path, nav_paths, truth_path=None, *, el_mask_deg: float = 15.0,
               systems=(GPS, BDS), approx_pos_ecef_m=None, tow_range_s=None,
               sigma0_pr_m: float = 1.0, sigma0_prr_mps: float = 0.1, repair_clock_jumps: bool = True,
               humidity: float = 0.7) -> GnssMeasurements:
    """RINEX 3 observation + navigation files -> GnssMeasurements (corrected, weighted, masked).

    obs_path: RINEX 3 observation file (GPS C1C/D1C/S1C, BeiDou B1I C2I/C1I); nav_paths: RINEX
    navigation file(s) with the GPS and BeiDou ephemerides (the first with GPSA/GPSB gives the
    Klobuchar coefficients). truth_path: GraphGNSSLib ground truth (week, tow, lat, lon, h); when
    given, only the epochs within its TOW span are kept, truth is matched to the nearest integer
    TOW, and ValueError is raised when the two do not overlap. tow_range_s: (first, last) TOW to keep.

    Corrections are evaluated at `approx_pos_ecef_m` (default: the file's APPROX POSITION XYZ),
    which is enough for elevation, Klobuchar and Saastamoinen over a few km (see notebook 14).
    sigma_pr_m = gogps_sigma(el, C/N0, sigma0_pr_m), sigma_prr_mps = gogps_sigma(el, C/N0, sigma0_prr_mps).
    meta holds the clock jumps (epoch index, n ms), the approximate position, the file names and
    the time spans read (tow_range_s for read_rinex_obs, nav_t_range_gps_s for the ephemeris).
    """
    obs_path = _existing_file(obs_path, "RINEX observation")
    if isinstance(nav_paths, (str, Path)):
        nav_paths = [nav_paths]
    nav_paths = [_existing_file(p, "RINEX navigation") for p in nav_paths]
    truth = None
    if truth_path is not None:
        truth_tow, truth_lla = read_tst_ground_truth(truth_path)
        truth = (np.round(truth_tow).astype(np.int64), geodesy.lla_to_ecef(truth_lla))
        span = (truth_tow.min(), truth_tow.max())
        tow_range_s = span if tow_range_s is None else (max(span[0], tow_range_s[0]), min(span[1], tow_range_s[1]))
        if tow_range_s[0] > tow_range_s[1]:
            raise ValueError("the requested tow_range_s does not overlap the ground truth")
    letters = {GPS: "G", BDS: "C"}
    obs = read_rinex_obs(obs_path, tuple(letters[s] for s in systems), tow_range_s=tow_range_s)

    # stack every (epoch, satellite) observation
    all_times = np.unique(np.concatenate([obs[letters[s]].time.values for s in systems if obs[letters[s]].sizes.get("time", 0)]
                                         or [np.array([], dtype="datetime64[ns]")]).astype("datetime64[ns]"))
    if all_times.size == 0:
        first, last = _header_time(obs_path, "TIME OF FIRST OBS"), _header_time(obs_path, "TIME OF LAST OBS")
        span = f" (the file spans {first.isoformat()} to {last.isoformat()} GPST)" if first and last else ""
        where = "" if tow_range_s is None else (
            f" overlaps TOW {tow_range_s[0]:.0f}-{tow_range_s[1]:.0f}"
            + (f" of the ground truth {Path(truth_path).name}" if truth_path is not None else ""))
        raise ValueError(f"{obs_path.name}: no GPS/BeiDou observation epoch{where}{span}")
    t_gps = _gps_seconds(all_times)
    tow = np.mod(t_gps, SECONDS_PER_WEEK)
    if tow_range_s is not None:
        keep_ep = (np.round(tow) >= tow_range_s[0]) & (np.round(tow) <= tow_range_s[1])
        if not np.any(keep_ep):
            raise ValueError(f"{obs_path.name}: no observation epoch overlaps TOW "
                             f"{tow_range_s[0]:.0f}-{tow_range_s[1]:.0f} (observations span TOW "
                             f"{tow.min():.0f}-{tow.max():.0f})")
        all_times, t_gps, tow = all_times[keep_ep], t_gps[keep_ep], tow[keep_ep]
    eph = BroadcastEphemeris.from_rinex(nav_paths, (t_gps[0], t_gps[-1]))
    ep_rows, sv_rows, sys_rows, P_rows, D_rows, S_rows = [], [], [], [], [], []
    for s in systems:
        arr = _obs_arrays(obs[letters[s]], s, letters[s])
        if arr is None:
            continue
        times, svs, P, D, S = arr
        idx = np.searchsorted(all_times, times.astype("datetime64[ns]"))
        inside = (idx < all_times.size) & (all_times[np.minimum(idx, all_times.size - 1)] == times.astype("datetime64[ns]"))
        for j, name in enumerate(svs):
            ok = inside & np.isfinite(P[:, j]) & (P[:, j] > 1e7)
            ep_rows.append(idx[ok])
            sv_rows.append(np.full(int(ok.sum()), name, dtype="<U3"))
            sys_rows.append(np.full(int(ok.sum()), s))
            P_rows.append(P[ok, j]); D_rows.append(D[ok, j]); S_rows.append(S[ok, j])
    ep = np.concatenate(ep_rows)
    order = np.lexsort((np.concatenate(sv_rows), ep))
    ep = ep[order]
    sv = np.concatenate(sv_rows)[order]
    system = np.concatenate(sys_rows)[order].astype(np.int64)
    P = np.concatenate(P_rows)[order]
    D = np.concatenate(D_rows)[order]
    cn0 = np.concatenate(S_rows)[order]

    # satellite states at transmit time
    t_rx = t_gps[ep]
    t_tx, rec = transmit_time(eph, sv, t_rx, P)
    pos_sv, vel_sv, dts, ddts = satellite_states(eph, sv, t_tx, rec=rec)
    have_eph = rec >= 0

    # geometry and atmosphere at the approximate receiver position
    if approx_pos_ecef_m is None:
        approx = obs[letters[systems[0]]].attrs.get("position")
        if approx is None or not np.all(np.isfinite(approx)) or np.linalg.norm(approx) < 6e6:
            raise ValueError(f"{obs_path.name} has no APPROX POSITION XYZ: pass approx_pos_ecef_m")
        approx_pos_ecef_m = np.asarray(approx, dtype=float)
    p0 = np.asarray(approx_pos_ecef_m, dtype=float)
    lla0 = geodesy.ecef_to_lla(p0)
    el = np.full(ep.shape, np.nan)
    az = np.full(ep.shape, np.nan)
    el[have_eph], az[have_eph] = geodesy.elevation_azimuth(p0, pos_sv[have_eph])
    lam = C_MPS / np.where(system == BDS, FREQ_HZ[BDS], FREQ_HZ[GPS])
    if eph.ion_alpha is None:
        raise ValueError("no GPS Klobuchar coefficients (GPSA/GPSB or ION ALPHA/BETA) in the navigation files")
    iono = klobuchar_delay_m(t_rx, lla0[0], lla0[1], el, az, eph.ion_alpha, eph.ion_beta)
    iono *= (FREQ_HZ[GPS] * lam / C_MPS) ** 2  # scaled from L1 to each signal: (f_L1 / f)^2
    tropo = saastamoinen_delay_m(lla0[0], lla0[2], el, humidity)
    pr = P + C_MPS * dts - iono - tropo
    prr = -lam * D + C_MPS * ddts

    # elevation mask (rows without ephemeris go too)
    keep = have_eph & (el >= el_mask_deg)
    ep, sv, system, pr, prr, cn0, el, az = ep[keep], sv[keep], system[keep], pr[keep], prr[keep], cn0[keep], el[keep], az[keep]
    pos_sv, vel_sv = pos_sv[keep], vel_sv[keep]

    t_s = t_gps - t_gps[0]
    jumps = detect_clock_jumps(ep, sv, pr, prr, t_s)
    if repair_clock_jumps and np.any(jumps):
        # the time tags jump with the receiver clock: repair both, so that t_s runs with GPS time
        pr = pr - np.cumsum(jumps)[ep] * MS_M
        tow = tow - np.cumsum(jumps) * 1e-3
        t_s = t_s - np.cumsum(jumps) * 1e-3
    jump_epochs = np.flatnonzero(jumps)

    meas = GnssMeasurements(
        t_s=t_s, epoch=ep, sv=sv, system=system, pos_sv_ecef_m=pos_sv, vel_sv_ecef_mps=vel_sv,
        pr_m=pr, prr_mps=prr, sigma_pr_m=gogps_sigma(el, cn0, sigma0_pr_m),
        sigma_prr_mps=gogps_sigma(el, cn0, sigma0_prr_mps), cn0_dbhz=cn0, el_deg=el, az_deg=az,
        tow_s=tow,
        meta=dict(source=obs_path.name, nav=[p.name for p in nav_paths], approx_pos_ecef_m=p0,
                  tow_range_s=None if tow_range_s is None else tuple(float(v) for v in tow_range_s),
                  nav_t_range_gps_s=(float(t_gps[0]), float(t_gps[-1])),
                  el_mask_deg=el_mask_deg, gps_week=int(t_gps[0] // SECONDS_PER_WEEK),
                  clock_jumps=[(int(k), int(jumps[k])) for k in jump_epochs],
                  clock_jumps_repaired=bool(repair_clock_jumps)))
    if truth is not None:
        _attach_truth(meas, np.round(tow).astype(np.int64), *truth, what=Path(truth_path).name)
    return meas


def _attach_truth(meas: GnssMeasurements, key_meas: np.ndarray, key_truth: np.ndarray,
                  truth_pos_ecef_m: np.ndarray, what: str) -> None:
    """Fill truth_pos/vel by exact key match (integer TOW or milliseconds); NaN elsewhere."""
    order = np.argsort(key_truth)
    kt, pt = key_truth[order], truth_pos_ecef_m[order]
    idx = np.clip(np.searchsorted(kt, key_meas), 0, kt.size - 1)
    hit = kt[idx] == key_meas
    if not np.any(hit):
        raise ValueError(f"no measurement epoch overlaps the ground truth of {what} "
                         f"(truth keys {kt[0]}..{kt[-1]}, measurement keys {key_meas.min()}..{key_meas.max()})")
    pos = np.full((meas.n_epochs, 3), np.nan)
    pos[hit] = pt[idx[hit]]
    t_truth = kt.astype(float) if kt.dtype.kind in "iu" else kt
    scale = 1e-3 if np.median(np.diff(kt)) > 100 else 1.0  # milliseconds keys -> seconds
    vel_all = _truth_velocity(t_truth * scale, pt)
    vel = np.full((meas.n_epochs, 3), np.nan)
    vel[hit] = vel_all[idx[hit]]
    meas.truth_pos_ecef_m = pos
    meas.truth_vel_ecef_mps = vel
    meas.meta["truth_epochs"] = int(hit.sum())


def load_urban_canyon(data_dir=None, **kwargs) -> GnssMeasurements:
    """The Hong Kong TST urban-canyon drive of Wen & Hsu (ICRA 2021), 485 epochs with ground truth.

    u-blox M8T GPS L1 + BeiDou B1I at 1 Hz, TOW 46701-47185 of GPS week 2051 (2019-04-28), with
    SPAN-CPT ground truth. `data_dir`: the data folder (holding real/graphgnsslib/...) or the
    gps_solution_TST folder itself; default $COURSE_DATA_DIR, then ../shared/data. Keyword
    arguments go to :func:`load_rinex`.
    """
    files = URBAN_CANYON_FILES
    if data_dir is not None and (Path(data_dir) / files["obs"]).is_file():
        folder = Path(data_dir)
    else:
        folder = data_path(*URBAN_CANYON_DIR, data_dir=data_dir)
    for name in (files["obs"], *files["nav"], files["truth"]):
        if not (folder / name).is_file():
            raise DataNotFoundError(f"{name} not found in {folder}. {_WHERE_TO_GET}")
    return load_rinex(folder / files["obs"], [folder / n for n in files["nav"]], folder / files["truth"], **kwargs)


def load_rinex_folder(folder, **kwargs) -> GnssMeasurements:
    """A recording in the GraphGNSSLib layout: one folder holding one RINEX observation file
    (``*.obs`` or ``*.??o``), its GPS/BeiDou navigation files (``*.??n``, ``*.??b``, ``*.nav``,
    ``*.rnx``) and a ground-truth CSV (week or TOW, TOW, lat, lon, h). Keyword arguments go to
    :func:`load_rinex`. E.g. ``gps_solution_TST`` (the drive) or ``gps_solution_TST2`` (static)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataNotFoundError(f"folder not found: {folder}. {_WHERE_TO_GET}")
    files = sorted(p for p in folder.iterdir() if p.is_file())
    obs = [p for p in files if p.suffix.lower() == ".obs" or (len(p.suffix) == 4 and p.suffix.lower().endswith("o"))]
    nav = [p for p in files if (len(p.suffix) == 4 and p.suffix.lower()[-1] in "nb") or p.suffix.lower() in (".nav", ".rnx")]
    truth = [p for p in files if p.suffix.lower() == ".csv"]
    if len(obs) != 1 or not nav or len(truth) > 1:
        raise DataNotFoundError(f"{folder} should hold one observation file, GPS/BeiDou navigation files and at "
                                f"most one ground-truth CSV; found obs {[p.name for p in obs]}, nav "
                                f"{[p.name for p in nav]}, csv {[p.name for p in truth]}. {_WHERE_TO_GET}")
    return load_rinex(obs[0], nav, truth[0] if truth else None, **kwargs)


# ---- GSDC smartphone logs ----------------------------------------------------------------------------

def _read_csv_columns(path, what: str) -> dict:
    path = _existing_file(path, what)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path.name} is empty") from None
        rows = [r for r in reader if r]
    cols = {h: [r[i] if i < len(r) else "" for r in rows] for i, h in enumerate(header)}
    return cols


def _num(cols: dict, name: str, path) -> np.ndarray:
    if name not in cols:
        raise ValueError(f"{Path(path).name} lacks the column {name!r}")
    return np.array([float(v) if v not in ("", "NaN", "nan") else np.nan for v in cols[name]])


_GSDC_SIGNALS = {("1", "GPS_L1"): GPS, ("1", "GPS_L1_CA"): GPS, ("5", "BDS_B1I"): BDS}


def _gsdc_measurements(t_key, sv_sys, svid, pr, prr, pos, vel, cn0, el, az, sigma_pr, tow,
                       source: str, weighting: str, sigma0_pr_m: float, sigma0_prr_mps: float,
                       el_mask_deg: float) -> GnssMeasurements:
    keep = np.isfinite(pr) & np.all(np.isfinite(pos), axis=1) & ~(el < el_mask_deg)
    t_key, sv_sys, svid, pr, prr, pos, vel, cn0, el, az, sigma_pr, tow = (
        a[keep] for a in (t_key, sv_sys, svid, pr, prr, pos, vel, cn0, el, az, sigma_pr, tow))
    if t_key.size == 0:
        raise ValueError(f"{source}: no GPS L1 / BeiDou B1I measurement left")
    keys, ep = np.unique(t_key, return_inverse=True)
    sv = np.array([("G" if s == GPS else "C") + f"{int(n):02d}" for s, n in zip(sv_sys, svid)])
    order = np.lexsort((sv, ep))
    ep, sv, sv_sys, pr, prr, pos, vel, cn0, el, az, sigma_pr = (
        a[order] for a in (ep, sv, sv_sys, pr, prr, pos, vel, cn0, el, az, sigma_pr))
    tow_ep = np.array([tow[order][ep == k][0] for k in range(keys.size)])
    t_s = (keys - keys[0]).astype(float) * 1e-3
    if weighting == "gogps":
        s_pr, s_prr = gogps_sigma(el, cn0, sigma0_pr_m), gogps_sigma(el, cn0, sigma0_prr_mps)
    elif weighting == "reported":
        s_pr, s_prr = sigma_pr, gogps_sigma(el, cn0, sigma0_prr_mps)
    else:
        raise ValueError(f"weighting must be 'gogps' or 'reported', got {weighting!r}")
    return GnssMeasurements(t_s=t_s, epoch=ep, sv=sv, system=sv_sys, pos_sv_ecef_m=pos,
                            vel_sv_ecef_mps=vel, pr_m=pr, prr_mps=prr, sigma_pr_m=s_pr,
                            sigma_prr_mps=np.where(np.isfinite(s_prr), s_prr, 1.0), cn0_dbhz=cn0,
                            el_deg=el, az_deg=az, tow_s=tow_ep,
                            meta=dict(source=source, time_keys_ms=keys, weighting=weighting))


def load_gsdc_device_gnss(path, truth_path=None, *, weighting: str = "gogps", sigma0_pr_m: float = 1.0,
                          sigma0_prr_mps: float = 0.1, el_mask_deg: float = 0.0) -> GnssMeasurements:
    """GSDC 2022/2023 ``device_gnss.csv`` (+ ``ground_truth.csv``) -> GnssMeasurements.

    Keeps GPS L1 C/A and BeiDou B1I rows. Corrected pseudorange (as gnss_lib_py):
    rho = RawPseudorangeMeters + SvClockBiasMeters - IsrbMeters - IonosphericDelayMeters
    - TroposphericDelayMeters; rate = PseudorangeRateMetersPerSecond + SvClockDriftMetersPerSecond.
    Satellite positions are the file's (transmit time, ECEF frame of transmit time). Epochs are
    the utcTimeMillis values; truth is matched on UnixTimeMillis. weighting: "gogps" (C/N0 and
    elevation, as for RINEX) or "reported" (RawPseudorangeUncertaintyMeters).
    """
    cols = _read_csv_columns(path, "GSDC device_gnss")
    if "MessageType" in cols:
        raw = np.array([m == "Raw" for m in cols["MessageType"]])
        cols = {k: [v for v, r in zip(vs, raw) if r] for k, vs in cols.items()}
    sig = [_GSDC_SIGNALS.get((c, s), -1) for c, s in zip(cols.get("ConstellationType", []), cols.get("SignalType", []))]
    sv_sys = np.asarray(sig, dtype=np.int64)
    n = lambda name: _num(cols, name, path)
    pr = n("RawPseudorangeMeters") + n("SvClockBiasMeters") - n("IsrbMeters") - n("IonosphericDelayMeters") - n("TroposphericDelayMeters")
    prr = n("PseudorangeRateMetersPerSecond") + n("SvClockDriftMetersPerSecond")
    pos = np.stack([n("SvPositionXEcefMeters"), n("SvPositionYEcefMeters"), n("SvPositionZEcefMeters")], axis=1)
    vel = np.stack([n("SvVelocityXEcefMetersPerSecond"), n("SvVelocityYEcefMetersPerSecond"), n("SvVelocityZEcefMetersPerSecond")], axis=1)
    t_key = n("utcTimeMillis").astype(np.int64)
    tow = np.mod(n("ArrivalTimeNanosSinceGpsEpoch") * 1e-9, SECONDS_PER_WEEK)
    ok = sv_sys >= 0
    pr = np.where(ok, pr, np.nan)
    meas = _gsdc_measurements(t_key, np.where(ok, sv_sys, 0), n("Svid"), pr, prr, pos, vel, n("Cn0DbHz"),
                              n("SvElevationDegrees"), n("SvAzimuthDegrees"), n("RawPseudorangeUncertaintyMeters"),
                              tow, Path(path).name, weighting, sigma0_pr_m, sigma0_prr_mps, el_mask_deg)
    if truth_path is not None:
        gt = _read_csv_columns(truth_path, "GSDC ground truth")
        lla = np.stack([_num(gt, "LatitudeDegrees", truth_path), _num(gt, "LongitudeDegrees", truth_path),
                        np.nan_to_num(_num(gt, "AltitudeMeters", truth_path))], axis=1)
        _attach_truth(meas, meas.meta["time_keys_ms"], _num(gt, "UnixTimeMillis", truth_path).astype(np.int64),
                      geodesy.lla_to_ecef(lla), Path(truth_path).name)
    return meas


def load_gsdc_derived(path, truth_path=None, *, weighting: str = "reported", sigma0_prr_mps: float = 0.1,
                      remove_timing_outliers: bool = True) -> GnssMeasurements:
    """GSDC 2021 ``*_derived.csv`` (+ ``*_ground_truth.csv``) -> GnssMeasurements.

    Applies the competition hosts' corrections (as gnss_lib_py): each derived timestamp belongs to
    the previous raw epoch (the first epoch is dropped), rows with millisSinceGpsEpoch -
    receivedSvTimeInGpsNanos / 1e6 outside (0, 300) ms are timing outliers, and the ground-truth
    height is reported 61 m too high. rho = rawPrM + satClkBiasM - isrbM - ionoDelayM - tropoDelayM.
    The file has no C/N0, no elevation and no pseudorange rate: el/az are computed from the ground
    truth when it is given (NaN otherwise), prr_mps is NaN, and the default weighting uses rawPrUncM.
    """
    cols = _read_csv_columns(path, "GSDC derived")
    n = lambda name: _num(cols, name, path)
    millis = n("millisSinceGpsEpoch").astype(np.int64)
    stamps = np.unique(millis)
    if stamps.size < 2:
        raise ValueError(f"{Path(path).name}: fewer than two epochs, cannot apply the timestamp correction")
    prev = dict(zip(stamps[1:], stamps[:-1]))
    keep = millis != stamps[0]
    millis = np.array([prev.get(m, m) for m in millis])
    if remove_timing_outliers:
        dms = millis - n("receivedSvTimeInGpsNanos") / 1e6
        keep &= (dms > 0) & (dms < 300)
    sig = np.asarray([_GSDC_SIGNALS.get((c, s), -1) for c, s in zip(cols["constellationType"], cols["signalType"])])
    keep &= sig >= 0
    pr = n("rawPrM") + n("satClkBiasM") - n("isrbM") - n("ionoDelayM") - n("tropoDelayM")
    prr = np.full(pr.shape, np.nan)  # no pseudorange rate in the 2021 derived files
    pos = np.stack([n("xSatPosM"), n("ySatPosM"), n("zSatPosM")], axis=1)
    vel = np.stack([n("xSatVelMps"), n("ySatVelMps"), n("zSatVelMps")], axis=1)
    truth = None
    if truth_path is not None:
        gt = _read_csv_columns(truth_path, "GSDC ground truth")
        lla = np.stack([_num(gt, "latDeg", truth_path), _num(gt, "lngDeg", truth_path),
                        _num(gt, "heightAboveWgs84EllipsoidM", truth_path) - 61.0], axis=1)
        truth = (_num(gt, "millisSinceGpsEpoch", truth_path).astype(np.int64), geodesy.lla_to_ecef(lla))
    el = np.full(pr.shape, np.nan)
    az = np.full(pr.shape, np.nan)
    if truth is not None:
        kt = truth[0]
        j = np.clip(np.searchsorted(np.sort(kt), millis), 0, kt.size - 1)
        p_rx = truth[1][np.argsort(kt)][j]
        el, az = geodesy.elevation_azimuth(p_rx, pos)
    pr = np.where(keep, pr, np.nan)
    tow = np.mod(millis * 1e-3, SECONDS_PER_WEEK)
    meas = _gsdc_measurements(millis, np.where(sig >= 0, sig, 0), n("svid"), pr, prr, pos, vel,
                              np.full(pr.shape, np.nan), el, az, n("rawPrUncM"), tow, Path(path).name,
                              weighting, 1.0, sigma0_prr_mps, -90.0)
    if truth is not None:
        _attach_truth(meas, meas.meta["time_keys_ms"], truth[0], truth[1], Path(truth_path).name)
    return meas
