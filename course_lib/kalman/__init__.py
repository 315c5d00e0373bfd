"""Kalman filtering (floor 2b, estimators). Derived in notebooks/09_kalman_filter.ipynb.

The Kalman filter is the MAP estimator of the lecture under its two assumptions: the state is a
first-order Markov process, x_k = F x_{k-1} + w_k, and every density is Gaussian, w_k ~ N(0, Q),
z_k = H x_k + v_k, v_k ~ N(0, R). The two steps, in the lecture's notation:

  predict   x^- = F x^+                      P^- = F P^+ F^T + Q
  update    y = z - H x^-  (innovation)      S = H P^- H^T + R
            K = P^- H^T S^{-1}               x^+ = x^- + K y
            P^+ = (I - K H) P^- (I - K H)^T + K R K^T          (Joseph form)

The Joseph form is used because it keeps P symmetric positive semi-definite in floating point and
is exact for any gain K, not only the optimal one. The extended Kalman filter (EKF) replaces F x
by f(x) and H x by h(x), with F and H the Jacobians at the current estimate; the iterated EKF
relinearizes h within one update (Gauss-Newton on the update's MAP cost).

Robust updates use the losses of course_lib.robust, the same objects as the factor graph's
kernels: each component's normalized innovation u_i = y_i / sqrt(S_ii) gives the IRLS weight
w_i = loss.weight(u_i), and the component's noise is scaled by 1 / w_i (R_ij <- R_ij / sqrt(w_i w_j)):
Huber scales R_i by max(1, |u_i| / k) (bounded influence), Cauchy by 1 + (u_i / k)^2
(redescending), robust.CauchyLike by max(1, u_i^2 / k^2) (the historic "inflate" gate). The hard
chi-square gate leaves the components with u_i^2 above chi2_gate(probability) out.

Contents
  KalmanFilter, ExtendedKalmanFilter   the two filters (attributes x, P, F, Q, H, R, K, y, S);
                                        public steps predict / update, predict_to / update_innovation
  chi2_gate                             innovation gate: a chi-square quantile for y_i^2 / S_ii
  robust_scales                         the noise scale factors of a robust update
  rts_smoother, RtsResult               Rauch-Tung-Striebel fixed-interval smoother
  white_acceleration_q, clock_q, gnss_process_model   re-exported from course_lib.process
  gnss_ekf, GnssEkf, GnssEkfResult      the GNSS EKF of the course (kalman/gnss_filter.py), built on the EKF's steps

One file per job: kalman/filters.py (the filters, the smoother, the gates) and kalman/gnss_filter.py
(the GNSS EKF); the GNSS EKF imports the filters, never the other way.
"""
from __future__ import annotations

from .filters import (ExtendedKalmanFilter, KalmanFilter, RtsResult, chi2_gate, clock_q, gnss_process_model,
                      robust_scales, rts_smoother, white_acceleration_q)
from .gnss_filter import EPOCH_STATUS, GATINGS, GnssEkf, GnssEkfResult, gnss_ekf

__all__ = [
    "KalmanFilter", "ExtendedKalmanFilter", "rts_smoother", "RtsResult", "white_acceleration_q",
    "clock_q", "gnss_process_model", "chi2_gate", "robust_scales",
    "gnss_ekf", "GnssEkf", "GnssEkfResult", "GATINGS", "EPOCH_STATUS",
]
