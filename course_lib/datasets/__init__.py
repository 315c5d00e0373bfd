"""Real GNSS data into the course's one measurement structure (floor 3, data).

Two kinds of recordings become a :class:`course_lib.gnss.GnssMeasurements`, the same arrays that
`course_lib.scenarios` produces, so WLS, the EKF and FGO run unchanged on real and simulated data:

* RINEX 3 observation + navigation files (read with ``georinex``), e.g. the Hong Kong TST
  urban-canyon drive of Wen & Hsu (ICRA 2021): :func:`load_rinex`, :func:`load_urban_canyon`;
* Google Smartphone Decimeter Challenge logs (``device_gnss.csv`` of 2022/2023 and
  ``*_derived.csv`` of 2021), which already carry satellite states and corrections:
  :func:`load_gsdc_device_gnss`, :func:`load_gsdc_derived`.

The package, one job per module:

* ``registry``  every data file the kit uses: SHA-256, size, upstream URL pinned to a commit,
                licence and citation (:data:`REGISTRY`, :data:`SOURCES`);
* ``fetching``  :func:`fetch` a file by name (mirror, cache or verified download), :func:`fetch_all`;
* ``errors``    :class:`DataNotFoundError` and where to get the files;
* ``paths``     :func:`data_path` (a caller's folder, else `fetch`);
* ``rinex``     RINEX readers with their damaged-file checks, :func:`read_ephemeris`;
* ``pipeline``  :func:`load_rinex` as named steps (stack, satellite states, corrections, mask, clock jumps);
* ``truth``, ``tst``, ``gsdc``  ground truth, the TST recordings, the smartphone logs.

The models it applies live on floor 2a: ``course_lib.gnss_broadcast`` (orbits, clocks, transmit
time) and ``course_lib.gnss_corrections`` (Klobuchar, Saastamoinen, goGPS weights, clock jumps);
their names are re-exported here as before. Derived step by step in
notebooks/14_real_urban_canyon.ipynb.
"""
from __future__ import annotations

from ..gnss_broadcast import (BDT_MINUS_GPST_S, BDT_WEEK_OFFSET, FREQ_HZ, GEO_PRNS, MU_BDS_M3PS2, MU_GPS_M3PS2,
                              OMEGA_E_BDS_RADPS, OMEGA_E_GPS_RADPS, SECONDS_PER_WEEK, gps_seconds,
                              satellite_states, transmit_time)
from ..gnss_corrections import (MS_M, TROPO_MAPPINGS, detect_clock_jumps, gogps_sigma, klobuchar_delay_m,
                                saastamoinen_delay_m, tropo_mapping)
from .fetching import DataIntegrityError, cache_dir, citation, fetch, fetch_all, fetch_path, mirror_dirs
from .gsdc import csv_column, load_gsdc_derived, load_gsdc_device_gnss, read_csv_columns
from .errors import WHERE_TO_GET, DataNotFoundError
from .paths import data_path
from .pipeline import (RinexRows, correct_observations, elevation_mask, load_rinex, observation_epochs,
                       repair_receiver_clock_jumps, satellite_states_at_transmit, stack_observations,
                       to_measurements, truth_window)
from .registry import REGISTRY, SOURCES, upstream_url
from .rinex import BroadcastEphemeris, read_ephemeris, read_rinex_nav, read_rinex_obs
from .truth import attach_truth, read_tst_ground_truth
from .tst import PAPER_TABLE, STATIC_DIR, URBAN_CANYON_DIR, URBAN_CANYON_FILES, load_rinex_folder, load_urban_canyon


__all__ = [
    "DataNotFoundError", "DataIntegrityError", "data_path", "fetch", "fetch_all", "fetch_path", "cache_dir",
    "mirror_dirs", "citation", "REGISTRY", "SOURCES", "upstream_url",
    "read_rinex_obs", "read_rinex_nav", "read_ephemeris", "BroadcastEphemeris",
    "satellite_states", "transmit_time", "gps_seconds", "klobuchar_delay_m", "saastamoinen_delay_m",
    "tropo_mapping", "gogps_sigma", "detect_clock_jumps", "read_tst_ground_truth", "load_rinex",
    "load_rinex_folder", "load_urban_canyon", "load_gsdc_device_gnss", "load_gsdc_derived",
    "URBAN_CANYON_DIR", "URBAN_CANYON_FILES", "STATIC_DIR", "PAPER_TABLE",
    "RinexRows", "truth_window", "observation_epochs", "stack_observations", "satellite_states_at_transmit",
    "correct_observations", "elevation_mask", "repair_receiver_clock_jumps", "to_measurements", "attach_truth",
    "read_csv_columns", "csv_column",
]
