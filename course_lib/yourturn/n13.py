"""Exercises of notebooks/13_ekf_vs_fgo.ipynb."""
import numpy as np

from .core import choice, numeric


numeric(
    "13.lag_delay", "how long after its measurement the lagged window estimate is final",
    solve=lambda window, rate_hz: (window - 1) / rate_hz, unit="s", rtol=1e-9,
    mistakes=lambda expected, window, rate_hz: [
        (window / rate_hz, "one epoch too many: count again when epoch k leaves the window"),
        (0.0, "that is the causal (newest-state) estimate, not the lagged one"),
        (float(window - 1), "that is in epochs: divide by the rate to get seconds"),
        ((window - 1) * rate_hz, "epochs times the period, not times the rate: divide by the rate"),
    ],
    idea=("§5: a window of W epochs slides forward one epoch at a time; the oldest epoch's "
          "estimate is final when it leaves. Epochs come at rate_hz."),
    gap=("epoch k leaves the window when epoch k + __ arrives; the delay in seconds is that count"
         " / __."),
    example=lambda: dict(window=10, rate_hz=5.0))


choice(
    "13.uses_future", "the estimator that uses future measurements",
    answer="batch FGO", accept=("fgo", "batch", "fgo batch", "batch fgo (smoother)", "smoother"),
    explanations={
        "ekf": "the EKF is a filter: x_k uses z_0 .. z_k only",
        "wls": "WLS uses one epoch at a time",
        "sliding window": "the newest state of each window only sees the past: causal",
        "sliding window (newest state)": "the newest state of each window only sees the past: causal",
    },
    idea=("Which of them waits for the end of the data before it answers?"),
    gap=("one of them estimates every x_k from z_0 .. z_N (all epochs at once); a filter uses z_0 .. z___ "
         "only."))


def _schur(Lam):
    L = np.asarray(Lam, float)
    A, B, C = L[:2, :2], L[:2, 2:], L[2:, 2:]
    return C - B.T @ np.linalg.solve(A, B)


numeric(
    "13.schur", "the information on x_k after marginalizing x_k-1 (Schur complement)",
    solve=lambda Lam: _schur(Lam), rtol=1e-6, atol=1e-9,
    mistakes=lambda expected, Lam: [
        (np.asarray(Lam, float)[2:, 2:], "dropping x_k-1 throws away what it knew about x_k: "
                                         "marginalizing is not deleting its rows and columns"),
        (np.asarray(Lam, float)[2:, 2:] + np.asarray(Lam, float)[2:, :2] @ np.linalg.solve(
            np.asarray(Lam, float)[:2, :2], np.asarray(Lam, float)[:2, 2:]),
         "the sign of the correction is wrong: marginalizing removes information"),
        (np.linalg.inv(np.asarray(Lam, float))[2:, 2:], "that is the marginal covariance; the prior factor "
                                                        "needs the information, its inverse"),
        (np.asarray(Lam, float)[:2, :2] - np.asarray(Lam, float)[:2, 2:] @ np.linalg.solve(
            np.asarray(Lam, float)[2:, 2:], np.asarray(Lam, float)[2:, :2]),
         "that marginalizes x_k and keeps x_k-1: the old state is the one that leaves"),
        (np.asarray(Lam, float)[2:, 2:] - np.asarray(Lam, float)[2:, :2] @ np.asarray(Lam, float)[:2, 2:],
         "Lambda_11 must be inverted in the correction"),
    ],
    idea=("§5: marginalizing the old state out of a Gaussian in information form is a Schur "
          "complement: the block of x_k loses what passed through x_(k-1)."),
    gap=("with Lambda = [[L11, L12], [L21, L22]] (x_(k-1) first): L22 - L21 __ L12."),
    example=lambda: dict(Lam=np.array([[4.0, 1.0, -2.0, 0.5], [1.0, 3.0, 0.0, -1.0],
                                       [-2.0, 0.0, 5.0, 1.0], [0.5, -1.0, 1.0, 2.5]])))


def _cv_q(psd, dt):
    return psd * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])


numeric(
    "13.cv_q", "the process noise Q of one axis of the motion factor (white acceleration)",
    solve=lambda psd, dt: _cv_q(psd, dt), rtol=1e-6, halves=True,
    mistakes=lambda expected, psd, dt: [
        (psd * np.array([[dt**3, dt**2], [dt**2, dt]]), "the integrals over tau give factors that are missing here"),
        (psd * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]]),
         "that is the piecewise-constant acceleration model with a variance; q here is a PSD [m^2/s^3]"),
        (np.diag(np.diag(_cv_q(psd, dt))), "position and velocity errors are correlated: the off-diagonal is not zero"),
        (psd * np.array([[dt**2 / 2.0, dt**3 / 3.0], [dt**3 / 3.0, dt]]), "the position variance and the position-velocity covariance are swapped"),
    ],
    idea=("Notebook 09 §3 derives Q of the constant-velocity model from a white acceleration of "
          "PSD q: integrate its effect on position and velocity over one step."),
    gap=("Q = q [[dt^3 / __, dt^2 / __], [dt^2 / __, dt]]."),
    example=lambda: dict(psd=0.5, dt=2.0))
