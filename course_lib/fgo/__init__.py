"""Factor graph optimization for GNSS (and GNSS/INS) positioning (floor 2b, estimators).

Derived in notebooks/12_factor_graphs.ipynb; compared with the EKF in notebooks/13_ekf_vs_fgo.ipynb.

MAP estimation of all states X = (x_0 .. x_{N-1}) given all measurements is a product of factors,

    p(X | Z) ~ prod_i f_i(X_i),   f_i = exp(-1/2 ||r_i(X_i)||^2)   (Gaussian factor, whitened r_i)

so the MAP estimate minimises the lecture's cost

    e(X) = sum_i rho(||r_i(X_i)||),    r_i = Sigma_i^{-1/2} (h_i(X_i) - z_i)

(rho(u) = u^2/2 for Gaussian factors, a robust loss of course_lib.robust otherwise). Every factor
touches one or two consecutive epochs, so with the states ordered epoch by epoch the Jacobian J
is block-sparse and J^T J is block-banded (bandwidth about two state blocks): the linear step of
Gauss-Newton / Levenberg-Marquardt is a banded Cholesky, O(N) in the number of epochs.

State of one epoch (contract order): [x, y, z (ECEF m), vx, vy, vz (m/s), b_sys... (m), d (m/s)]
(velocity and drift optional, see StateLayout).

The package, one file per job:
  layout   StateLayout, StateViews, FgoError        what one epoch's state block holds
  kinds    FactorKind, whiteners, evaluators         one kind of factor, vectorized
  normal   KindPlan                                  the banded normal equations J^T J
  graph    FactorGraph                               factors over N epochs; residual, Jacobian, solve step
  solve    solve, FgoResult, check_graph_jacobian    GN / LM / IRLS with optim's convergence rules
  gnss_graph GnssFgoConfig, build_gnss_graph, solve_gnss, initial_states, imu_increments, solve_gnss_ins
  window   sliding_window, SlidingWindowResult       causal sliding windows with marginalization
The EKF-vs-FGO experiments (window_study, gain_split, the decomposition grid) are in course_lib.studies.
"""
from __future__ import annotations

from .. import gnss, optim, robust  # noqa: F401  (fgo.robust.Cauchy is what notebooks type)
from .gnss_graph import (ROBUST_CONFIG, GnssFgoConfig, accel_psd_ecef, build_gnss_graph,
                   clock_jumps, imu_increments, initial_states, solve_gnss, solve_gnss_ins)
from .graph import FactorGraph
from .kinds import FactorKind, whitener, whiteners
from .layout import FgoError, StateLayout, StateViews
from .normal import KindPlan
from .solve import FgoResult, check_graph_jacobian, solve
from .window import SlidingWindowResult, marginalize_oldest, sliding_window

__all__ = [
    "StateLayout", "StateViews", "FactorGraph", "FactorKind", "KindPlan", "FgoError", "FgoResult", "solve",
    "check_graph_jacobian", "GnssFgoConfig", "ROBUST_CONFIG", "accel_psd_ecef", "build_gnss_graph",
    "initial_states", "clock_jumps", "solve_gnss", "sliding_window", "SlidingWindowResult", "marginalize_oldest",
    "imu_increments", "solve_gnss_ins", "whitener", "whiteners",
]
