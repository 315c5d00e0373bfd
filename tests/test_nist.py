"""Levenberg-Marquardt against the NIST StRD certified values (27 problems x 2 starts).

Reference: NIST's certified parameters (11 significant digits). Figure of merit: the log relative
error LRE = -log10(|b - c| / |c|), minimum over the parameters. Acceptance: LRE >= 6 on at least
52 of the 54 solves with analytic (sympy-derived) Jacobians. scipy's MINPACK LM is run beside it
with the same Jacobians and tight tolerances, for the record (it reaches 53 of 54 here).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from datapaths import require_data
from nist_strd import MODELS, load_all, lre, read_problem

from course_lib import optim

TIGHT = dict(tol=0.0, rtol=1e-15, xtol=1e-15, gtol=0.0, max_iter=3000)


@pytest.fixture(scope="module")
def problems():
    return load_all(require_data("nist_strd"))


@pytest.mark.data
def test_models_reproduce_certified_rss(problems):
    """The sympy models evaluated at the certified parameters give the certified RSS (1e-9 relative;
    Lanczos1's certified RSS is 1.4e-25, zero up to the rounding of its parameters)."""
    for P in problems:
        rss = float(np.sum(P.residual(P.certified) ** 2))
        if P.name == "Lanczos1":
            assert rss < 1e-20
        else:
            assert rss == pytest.approx(P.certified_rss, rel=1e-9), P.name


@pytest.mark.data
def test_lm_reaches_six_digits_on_52_of_54(problems, capsys):
    ours_ok, scipy_ok, lines, false_success = 0, 0, [], []
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for P in problems:
            for s, x0 in enumerate(P.starts, start=1):
                res = optim.levenberg_marquardt(P.residual, P.jacobian, x0, **TIGHT)
                ref = least_squares(P.residual, x0, jac=P.jacobian, method="lm", xtol=1e-15, ftol=1e-15,
                                    gtol=1e-15, max_nfev=20000)
                a, b = lre(res.x, P), lre(ref.x, P)
                ours_ok += a >= 6
                scipy_ok += b >= 6
                if res.converged and a < 4:
                    false_success.append(f"{P.name} start {s}")
                lines.append(f"{P.name:9s} start {s}: course_lib LRE {a:4.1f} ({res.iterations:4d} it, "
                             f"converged={res.converged!s:5}) | scipy lm LRE {b:4.1f}")
    with capsys.disabled():
        print("\nNIST StRD, LRE >= 6: course_lib LM", ours_ok, "/ 54, scipy MINPACK LM", scipy_ok, "/ 54")
    assert ours_ok >= 52, "\n".join(lines)
    # a good solver reports failure rather than 'success' with a wrong answer
    assert not false_success, f"converged=True with fewer than 4 correct digits: {false_success}"


@pytest.mark.data
def test_reader_counts_and_levels():
    folder = require_data("nist_strd")
    P = read_problem(folder / "MGH10.dat")
    assert P.level == "Higher" and P.p == 3 and P.x.size == 16
    assert len(MODELS) == 27
