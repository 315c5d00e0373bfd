"""Exercises of notebooks/12_factor_graphs.ipynb."""
import numpy as np

from .core import choice, function, numeric
from .. import gnss, robust


def _pr_residual(p_rx_m, b_m, p_sv_m, rho_m, sigma_m):
    """Whitened residual of one pseudorange factor, r = (h(x) - z) / sigma (Sagnac included)."""
    h, _ = gnss.pseudorange(np.asarray(p_rx_m, float)[None], np.array([float(b_m)]),
                            np.asarray(p_sv_m, float)[None])
    return float((h[0] - rho_m) / sigma_m)


def _range_m(p_rx_m, p_sv_m):
    return float(np.linalg.norm(np.asarray(p_sv_m, float) - np.asarray(p_rx_m, float)))


def _sagnac_m(p_rx_m, p_sv_m):
    p, s = np.asarray(p_rx_m, float), np.asarray(p_sv_m, float)
    return gnss.OMEGA_E_RADPS / gnss.C_MPS * (s[0] * p[1] - s[1] * p[0])


def _by_hand(p_rx_m, b_m, p_sv_m, rho_m, sigma_m):
    """The same residual written out (what the likely mistakes are built from)."""
    return (_range_m(p_rx_m, p_sv_m) + _sagnac_m(p_rx_m, p_sv_m) + b_m - rho_m) / sigma_m


def _pr_cases(**ctx):
    rng = np.random.default_rng(12)
    cases = []
    for _ in range(4):
        p_rx = np.array([-2418000.0, 5386000.0, 2406000.0]) + rng.normal(0, 50.0, 3)
        up, u = p_rx / np.linalg.norm(p_rx), rng.normal(size=3)
        u = u - 2 * min(u @ up, 0.0) * up                    # a satellite above the horizon
        p_sv = p_rx + 2.1e7 * u / np.linalg.norm(u)
        b = float(rng.uniform(-300.0, 300.0))
        rho = _range_m(p_rx, p_sv) + _sagnac_m(p_rx, p_sv) + b + float(rng.normal(0, 20.0))
        cases.append((p_rx, b, p_sv, rho, float(rng.uniform(2.0, 6.0))))
    return cases


function(
    "12.pr_residual", "the whitened residual of one pseudorange factor",
    reference=_pr_residual, cases=_pr_cases, forbidden=(gnss.pseudorange, gnss.geometric_range),
    mistakes=[
        (lambda p, b, s, rho, sig: -_by_hand(p, b, s, rho, sig),
         "the sign: the residual is predicted minus measured, r = (h(x) - z) / sigma"),
        (lambda p, b, s, rho, sig: _by_hand(p, b, s, rho, sig) * sig,
         "not whitened: divide h(x) - z by the pseudorange sigma"),
        (lambda p, b, s, rho, sig: _by_hand(p, b, s, rho, sig) / sig,
         "divided by sigma^2: the whitened residual divides by sigma once (its square then carries 1/sigma^2)"),
        (lambda p, b, s, rho, sig: (_range_m(p, s) + b - rho) / sig,
         "the Sagnac term is missing: the Earth turns during the signal's flight (notebook 08)"),
        (lambda p, b, s, rho, sig: (_range_m(p, s) + _sagnac_m(p, s) - rho) / sig,
         "the receiver clock bias b is missing: it adds to every pseudorange of the epoch"),
    ],
    idea=("§5: the pseudorange factor's residual is predicted minus measured, whitened by the "
          "sigma; the prediction is notebook 08's full model with the Sagnac term and the clock."),
    gap=("r = (||p_sv - p_rx|| + (omega_e / c)(x_s y - y_s x) + __ - rho) / __ "
         "(gnss.OMEGA_E_RADPS, gnss.C_MPS)."),
    example=lambda: {})


def _n_unknowns(n_epochs, n_systems):
    return n_epochs * (3 + 3 + n_systems + 1)


numeric(
    "12.n_unknowns", "the number of unknowns of the batch graph",
    solve=lambda n_epochs, n_systems: _n_unknowns(n_epochs, n_systems), rtol=0.0, atol=0.0,
    mistakes=lambda expected, n_epochs, n_systems: [
        (n_epochs * (3 + 3 + 1 + 1), "count the clock: one bias per constellation, and the drift is a state too"),
        (n_epochs * (3 + 3 + 1), "count the clock: one bias per constellation plus the drift"),
        (n_epochs * (3 + n_systems + 1), "the velocity is a state too (the Doppler and motion factors need it)"),
        ((n_epochs - 1) * (3 + 3 + n_systems + 1), "every epoch has a state, the last one too: N states, N - 1 motion factors"),
    ],
    idea=("§2: count the state of one epoch of the graph (what the motion, clock and Doppler "
          "factors need), then count the epochs."),
    gap=("n = N_epochs * (3 position + 3 velocity + __ clock biases + __ drift)."),
    example=lambda: dict(n_epochs=600, n_systems=2))


numeric(
    "12.cauchy_weight", "the Cauchy IRLS weight of a pseudorange factor",
    solve=lambda u, k: float(robust.Cauchy(k).weight(u)), rtol=1e-4,
    mistakes=lambda expected, u, k: [
        (k / abs(u), "that is Huber's weight; Cauchy's falls faster"),
        (1.0 / (1.0 + abs(u) / k), "the ratio u/k enters squared"),
        (float(robust.Cauchy(k).rho(u)), "that is the cost rho(u), not the IRLS weight"),
        (float(robust.Cauchy(k).psi(u)), "that is the influence psi(u), not the weight (notebook 07 relates the two)"),
    ],
    idea=("§7 and notebook 07: the IRLS weight is the influence divided by u; Cauchy's cost grows"
          " like a logarithm."),
    gap=("w(u) = psi(u) / u; for Cauchy w(u) = 1 / (1 + (u / __)^__)."),
    example=lambda: dict(u=10.0, k=2.3849))


choice(
    "12.jtj_structure", "the structure of J^T J of a batch GNSS graph ordered epoch by epoch",
    answer="block tridiagonal",
    accept=("tridiagonal", "banded", "block banded", "block-banded", "block-tridiagonal", "band"),
    explanations={
        "dense": "a factor couples at most two neighbouring epochs: most entries of J^T J are zero",
        "diagonal": "the motion and clock factors couple x_k and x_k+1: there are off-diagonal blocks",
        "block diagonal": "the motion and clock factors couple x_k and x_k+1: blocks next to the diagonal too",
        "sparse": "true, but which pattern? Think of which pairs of epochs share a factor",
        "triangular": "J^T J is symmetric: a triangular matrix is the Cholesky factor, not J^T J",
    },
    idea=("§3: entry (i, j) of J^T J is non-zero only if a factor touches both states i and j. "
          "Which pairs of epochs share a factor?"),
    gap=("motion and clock factors link epoch k to k+1 only: blocks on the diagonal and __."))
