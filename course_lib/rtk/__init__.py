"""RTK: carrier-phase positioning relative to a base station (floor 2b, estimators).

Double differences, integer least squares (LAMBDA), cycle slips, and two estimators on the same
models: an RTK-EKF and an RTK factor graph (batch and sliding window). Derived in
notebooks/16_rtk_carrier_phase.ipynb.

- :mod:`course_lib.rtk.measurements`: RtkMeasurements, single/double differences, DD covariance,
  cycle-slip detection;
- :mod:`course_lib.rtk.ils`: LAMBDA decorrelation and the MLAMBDA search, the ratio test;
- :mod:`course_lib.rtk.fixing`: the DD observation model, fixing, partial fixing, the solution
  conditioned on the integers;
- :mod:`course_lib.rtk.common`: RtkConfig (the models, shared by all estimators) and RtkResult;
- :mod:`course_lib.rtk.ekf`, :mod:`course_lib.rtk.fgo`, :mod:`course_lib.rtk.window`: RTK-EKF,
  batch RTK-FGO and sliding-window RTK-FGO.

Data: course_lib.rtk_data (real RINEX base + rover), course_lib.scenarios_rtk (simulated).
"""
from .ils import LambdaCandidates, bootstrap_failure_rate, decorrelate, lambda_search, ltdl, ratio_test
from .measurements import (FREQ_L1_HZ, WAVELENGTH_L1_M, RtkMeasurements, dd_code_position, dd_code_positions, dd_covariance,
                           dd_operator, detect_cycle_slips, double_difference, reference_satellites,
                           sd_ranges, sigma_elevation_m, single_difference)
from .common import RtkConfig, RtkResult, accel_psd_ecef
from .fixing import (FIX_TESTS, AmbiguityFix, DdObservation, FixValidation, ar_eligible, conditioned_solution,
                     dd_observation, fix_ambiguities, fix_epoch, fix_state, gdop, robust_sd_weights)
from .ekf import rtk_ekf
from .fgo import ambiguity_arcs, lock_counts, rtk_fgo
from .window import rtk_fgo_window
