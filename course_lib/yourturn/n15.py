"""Your turn, notebook 15 (camera models): depth resolution, normalizing a pixel, the radial factor."""
from __future__ import annotations

import numpy as np

from .core import numeric


def _depth_step(focal_px, baseline_m, depth_m, disparity_step_px=1.0):
    return depth_m ** 2 / (focal_px * baseline_m) * disparity_step_px


numeric("15.depth_resolution", "depth change for one pixel of disparity",
        solve=lambda focal_px, baseline_m, depth_m, disparity_step_px=1.0: _depth_step(
            focal_px, baseline_m, depth_m, disparity_step_px),
        unit="m", rtol=1e-3,
        mistakes=lambda expected, focal_px, baseline_m, depth_m, disparity_step_px=1.0: [
            (depth_m / (focal_px * baseline_m) * disparity_step_px,
             "the depth error grows with the square of the depth."),
            (focal_px * baseline_m / depth_m ** 2 * disparity_step_px,
             "upside down: f b goes in the denominator."),
            (expected / 1000, "the baseline must be in metres, not millimetres."),
        ],
        idea=("§2: how much does the depth change for one pixel of disparity? Differentiate the "
              "stereo depth formula of §1 and write the result with the depth."),
        gap=("dZ/dd = -f b / d^2 = -Z^__ / (__): multiply by the disparity step."),
        example=lambda: dict(focal_px=700.0, baseline_m=0.12, depth_m=10.0))


def _normalized(uv_px, K):
    K = np.asarray(K, dtype=float)
    uv = np.asarray(uv_px, dtype=float)
    return np.array([(uv[0] - K[0, 2]) / K[0, 0], (uv[1] - K[1, 2]) / K[1, 1]])


numeric("15.normalize", "normalized image coordinates (x, y) of a pixel",
        solve=lambda uv_px, K: _normalized(uv_px, K),
        rtol=1e-6, atol=1e-9,
        mistakes=lambda expected, uv_px, K: [
            (np.asarray(uv_px, float) / np.diag(np.asarray(K, float))[:2],
             "subtract the principal point before dividing."),
            ((np.asarray(uv_px, float) - np.asarray(K, float)[:2, 2]) * np.diag(np.asarray(K, float))[:2],
             "divide by the focal lengths, do not multiply."),
            ((np.asarray(uv_px, float) - np.asarray(K, float)[:2, 2]) / np.diag(np.asarray(K, float))[1::-1],
             "fu and fv are swapped: x uses fu, y uses fv."),
            ((np.asarray(K, float) @ np.append(np.asarray(uv_px, float), 1.0))[:2],
             "that is K applied to the pixel: normalizing undoes K."),
        ],
        idea=("§3: normalized coordinates undo the intrinsic matrix K: remove the principal point"
              " and the focal lengths, axis by axis."),
        gap=("x = (u - __) / fu, y = (v - dv) / __."),
        example=lambda: dict(uv_px=np.array([100.0, 50.0]), K=np.array([[500.0, 0, 320.0], [0, 498.0, 240.0],
                                                                         [0, 0, 1.0]])))


def _radial(xy, k):
    r2 = float(np.dot(xy, xy))
    k1, k2, k3 = (list(k) + [0.0, 0.0, 0.0])[:3]
    return 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3


numeric("15.radial_factor", "radial distortion factor",
        solve=lambda xy, k: _radial(np.asarray(xy, float), k),
        rtol=1e-9,
        mistakes=lambda expected, xy, k: [
            (1 + k[0] * float(np.linalg.norm(xy)) + k[1] * float(np.linalg.norm(xy)) ** 2
             + k[2] * float(np.linalg.norm(xy)) ** 3, "the powers are of r^2 (r^2, r^4, r^6), not of r."),
            (expected - 1, "the factor starts with 1."),
            (1 + k[0] * float(np.dot(xy, xy)), "keep the k2 r^4 and k3 r^6 terms too."),
        ],
        idea=("§4: the radial factor is a polynomial in the squared distance r^2 of the "
              "normalized point from the centre."),
        gap=("1 + k1 r^2 + k2 r^__ + k3 r^__, with r^2 = x^2 + y^2."),
        example=lambda: dict(xy=np.array([0.56, 0.3213]), k=(-0.28, 0.07, 0.01)))
