"""Your turn, notebooks/16_rtk_carrier_phase.ipynb: double differences, one LAMBDA decorrelation
step, the fixed solution."""
from __future__ import annotations

import numpy as np

from .core import numeric


def _dd_m(phase_rover_cyc, phase_base_cyc, ref, wavelength_m):
    sd = wavelength_m * (np.asarray(phase_rover_cyc, float) - np.asarray(phase_base_cyc, float))
    others = [i for i in range(sd.size) if i != ref]
    return sd[others] - sd[ref]


def _dd_example():
    return dict(phase_rover_cyc=np.array([120_003_456.731, 98_765_432.118, 110_222_333.905, 101_010_101.402]),
                phase_base_cyc=np.array([120_001_111.250, 98_761_000.773, 110_220_000.111, 101_008_888.999]),
                ref=1, wavelength_m=0.19029367)


def _dd_mistakes(expected, phase_rover_cyc, phase_base_cyc, ref, wavelength_m):
    cyc = _dd_m(phase_rover_cyc, phase_base_cyc, ref, 1.0)
    sd = wavelength_m * (np.asarray(phase_rover_cyc, float) - np.asarray(phase_base_cyc, float))
    others = [i for i in range(sd.size) if i != ref]
    out = [(-expected, "the order is (rover - base) for the satellite minus (rover - base) for the reference: "
                        "check which you subtracted from which."),
            (cyc, "the phases are in cycles: multiply the single differences by the wavelength to get metres."),
            (sd[others], "that is the single difference (rover - base) of each satellite; a double difference "
                         "also subtracts the reference satellite's single difference (it removes the receiver clocks).")]
    first = 0 if ref != 0 else sd.size - 1
    out.append((np.array([sd[i] - sd[first] for i in range(sd.size) if i != ref]),
                "the reference is the satellite given by `ref` (the highest one): subtract its single difference."))
    return out


numeric("16.dd_phase", "double differences of the carrier phases [m]",
        solve=_dd_m, unit="m", rtol=0.0, atol=1e-4, mistakes=_dd_mistakes,
        idea=("§2: differences between receivers remove the satellite clock; differences between "
              "satellites then remove the receiver clocks. Phases are in cycles, the answer in "
              "metres."),
        gap=("DD_i = lambda [(phi_r - phi_b)_i - (phi_r - phi_b)___] for every satellite i other "
             "than ref."),
        example=_dd_example)


def _gauss_z(Q):
    """Q_z = Z^T Q Z after the integer Gauss transformation z_1 = a_1 - round(q12 / q22) a_2."""
    Q = np.asarray(Q, float)
    mu = np.round(Q[0, 1] / Q[1, 1])
    Z = np.array([[1.0, 0.0], [-mu, 1.0]])
    return Z.T @ Q @ Z


def _gauss_mistakes(expected, Q):
    Q = np.asarray(Q, float)
    mu_real = Q[0, 1] / Q[1, 1]
    Zr = np.array([[1.0, 0.0], [-mu_real, 1.0]])
    mu = np.round(mu_real)
    Zp = np.array([[1.0, 0.0], [mu, 1.0]])
    mu11 = np.round(Q[0, 1] / Q[0, 0])
    Z11 = np.array([[1.0, -mu11], [0.0, 1.0]])
    Z = np.array([[1.0, 0.0], [-mu, 1.0]])
    return [(Zr.T @ Q @ Zr, "mu must be an integer: only an integer Z keeps integer ambiguities "
                            "integer. Without rounding this is the conditional (real-valued) decorrelation."),
            (Zp.T @ Q @ Zp, "the sign of the transformation: z_1 = a_1 - mu a_2 removes the correlation, + adds to it."),
            (Z @ Q @ Z.T, "you applied the transformation the other way round (its transpose)."),
            (Z11.T @ Q @ Z11, "divide by q22, the variance of the ambiguity you subtract (a_2), not by q11.")]


numeric("16.gauss_step", "covariance after one integer Gauss transformation [cycles^2]",
        solve=_gauss_z, unit="cycles^2", rtol=1e-9, atol=1e-12, mistakes=_gauss_mistakes,
        idea=("§4: one integer Gauss transformation removes most of the correlation between two "
              "ambiguities with an integer multiple of one subtracted from the other; the "
              "covariance transforms with it."),
        gap=("mu = round(q12 / __); Z = [[1, 0], [-mu, 1]]; Q_z = Z^T Q __."),
        example=lambda: dict(Q=np.array([[4.0, 7.4], [7.4, 14.0]])))


def _fixed(x_float, Q_xa, Q_a, a_float, a_fixed):
    return np.asarray(x_float, float) - np.asarray(Q_xa, float) @ np.linalg.solve(
        np.asarray(Q_a, float), np.asarray(a_float, float) - np.asarray(a_fixed, float))


def _fixed_mistakes(expected, x_float, Q_xa, Q_a, a_float, a_fixed):
    x, Qxa, Qa = (np.asarray(v, float) for v in (x_float, Q_xa, Q_a))
    d = np.asarray(a_float, float) - np.asarray(a_fixed, float)
    return [(x + Qxa @ np.linalg.solve(Qa, d), "the sign of the correction is wrong: "
                                               "check which way fixing moves the ambiguities."),
            (x - Qxa @ (Qa @ d), "use the inverse of Q_a (solve Q_a y = a_float - a_fixed), not Q_a itself."),
            (x - Qxa @ d, "the cross-covariance alone ignores how well the ambiguities "
                          "were known."),
            (x, "the fixed solution differs from the float one: condition x on the integers.")]


numeric("16.fixed_solution", "position conditioned on the fixed integers [m]",
        solve=_fixed, unit="m", rtol=0.0, atol=1e-6, mistakes=_fixed_mistakes,
        idea=("§7: fixing the ambiguities conditions the position on them: the Gaussian "
              "conditional mean, through the cross-covariance of position and ambiguities."),
        gap=("x_fixed = x_float - Q_xa __ (a_float - a_fixed)."),
        example=lambda: dict(x_float=np.array([0.31, -0.12, 0.45]),
                             Q_xa=np.array([[0.02, 0.01], [-0.01, 0.015], [0.03, 0.02]]),
                             Q_a=np.array([[0.09, 0.04], [0.04, 0.07]]), a_float=np.array([3.3, -1.8]),
                             a_fixed=np.array([3.0, -2.0])))
