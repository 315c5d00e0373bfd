"""Camera models (floor 2): stereo depth, the pinhole model, lens distortion, back-projection, frames.

Derived in notebooks/15_camera_models.ipynb. Conventions used throughout:

- A pixel is (u, v) [px]: u along the image row (to the right), v down the column. A 3-D point in the
  camera frame is (X, Y, Z) [m], with Z the depth along the optical axis.
- Intrinsic matrix (pinhole model)::

      K = [[fu, s,  du],        [u, v, 1]^T = K [x, y, 1]^T,   x = X / Z,  y = Y / Z
           [0,  fv, dv],
           [0,  0,  1 ]]

  (x, y) are the *normalized* image coordinates (dimensionless; the point on the plane Z = 1).
- Radial-tangential (Brown-Conrady) distortion acts on normalized coordinates, ideal -> distorted::

      r^2 = x^2 + y^2
      x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)
      y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y

  (the convention of OpenCV and of most calibration tools). Undistorting an observed pixel means
  inverting this map: :func:`undistort` does it by Newton iteration to 1e-12.
- Stereo (rectified pair, baseline b along u): disparity d = u_left - u_right [px], depth
  Z = f b / d [m], and a disparity error dd gives a depth error dZ = Z^2 / (f b) dd.
- Rigid transform: P' = R P + t, with R a rotation (R^T R = I, det R = +1) and t in metres.

All functions are vectorized: pass one point as shape (2,) / (3,) or many as (N, 2) / (N, 3); the
result has the same leading shape.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._validate import as_array, positive

__all__ = [
    "disparity", "stereo_depth", "max_depth", "min_depth", "depth_resolution",
    "intrinsic_matrix", "pixel_to_normalized", "normalized_to_pixel", "project", "back_project",
    "Distortion", "distort", "distortion_jacobian", "undistort", "distort_pixels", "undistort_pixels",
    "as_rotation", "transform", "invert_transform", "UndistortionError",
]


# --------------------------------------------------------------------------------------- stereo
def disparity(u_left_px, u_right_px) -> np.ndarray:
    """Disparity d = u_left - u_right [px] of matched points of a rectified stereo pair (along u)."""
    u_l = as_array("u_left_px", u_left_px)
    u_r = as_array("u_right_px", u_right_px)
    try:
        return u_l - u_r
    except ValueError:
        raise ValueError(f"u_left_px and u_right_px must have the same shape, got {u_l.shape} and "
                         f"{u_r.shape}") from None


def stereo_depth(disparity_px, focal_px: float, baseline_m: float) -> np.ndarray | float:
    """Depth Z = f b / d [m] from the disparity d [px], the focal length f [px] and the baseline b [m].

    A point in front of the cameras has d > 0; d <= 0 (a wrong matching, a swapped image pair or the
    disparity taken along the wrong axis) raises ValueError.
    """
    d = as_array("disparity_px", disparity_px)
    f = positive("focal_px", focal_px)
    b = positive("baseline_m", baseline_m)
    if np.any(d <= 0):
        bad = np.ravel(d)[np.ravel(d) <= 0][0]
        raise ValueError(f"disparity_px must be > 0 for a point in front of the cameras, got {bad:g} px "
                         "(zero: no parallax or the wrong image axis; negative: left and right swapped)")
    Z = f * b / d
    return float(Z) if Z.ndim == 0 else Z


def max_depth(focal_px: float, baseline_m: float, min_disparity_px: float = 1.0) -> float:
    """Largest measurable depth Z_max = f b / d_min [m]: the smallest resolvable disparity (1 px by default)."""
    return stereo_depth(positive("min_disparity_px", min_disparity_px), focal_px, baseline_m)


def min_depth(focal_px: float, baseline_m: float, image_width_px: float) -> float:
    """Smallest measurable depth Z_min = f b / d_max [m], with d_max the image width [px].

    Nearer points leave the field of view of one camera before their disparity can grow further.
    """
    return stereo_depth(positive("image_width_px", image_width_px), focal_px, baseline_m)


def depth_resolution(depth_m, focal_px: float, baseline_m: float, disparity_step_px: float = 1.0):
    """Depth change dZ = Z^2 / (f b) dd [m] caused by a disparity change dd [px] at depth Z [m].

    First-order (from dZ/dd = -f b / d^2 = -Z^2 / (f b)); magnitude returned. Quadratic in Z: the
    resolution falls quickly with depth.
    """
    Z = as_array("depth_m", depth_m)
    if np.any(Z <= 0):
        raise ValueError("depth_m must be > 0 (a point in front of the cameras)")
    f = positive("focal_px", focal_px)
    b = positive("baseline_m", baseline_m)
    dd = positive("disparity_step_px", disparity_step_px)
    dZ = Z**2 / (f * b) * dd
    return float(dZ) if dZ.ndim == 0 else dZ


# --------------------------------------------------------------------------------------- pinhole
def intrinsic_matrix(fu_px: float, fv_px: float, du_px: float, dv_px: float, skew: float = 0.0) -> np.ndarray:
    """K = [[fu, s, du], [0, fv, dv], [0, 0, 1]]: focal lengths fu, fv [px], principal point (du, dv) [px]."""
    fu = positive("fu_px", fu_px)
    fv = positive("fv_px", fv_px)
    du, dv, s = (float(as_array(n, v, ndim=0)) for n, v in (("du_px", du_px), ("dv_px", dv_px), ("skew", skew)))
    return np.array([[fu, s, du], [0.0, fv, dv], [0.0, 0.0, 1.0]])


def _as_K(K) -> np.ndarray:
    K = as_array("K", K, shape=(3, 3))
    if not (np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError("K must be an intrinsic matrix [[fu, s, du], [0, fv, dv], [0, 0, 1]] with fu, fv > 0 "
                         f"(got last row {K[2].tolist()}, fu={K[0, 0]:g}, fv={K[1, 1]:g}); is it transposed?")
    return K


def _points(name: str, value, dim: int) -> np.ndarray:
    arr = as_array(name, value)
    if arr.ndim not in (1, 2) or arr.shape[-1] != dim:
        raise ValueError(f"{name} must have shape ({dim},) or (N, {dim}), got {arr.shape}")
    return arr


def pixel_to_normalized(uv_px, K) -> np.ndarray:
    """Normalized coordinates (x, y) = first two rows of K^-1 [u, v, 1]^T (shape (2,) or (N, 2))."""
    uv = _points("uv_px", uv_px, 2)
    K = _as_K(K)
    fu, s, du, fv, dv = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    y = (uv[..., 1] - dv) / fv
    x = (uv[..., 0] - du - s * y) / fu
    return np.stack([x, y], axis=-1)


def normalized_to_pixel(xy, K) -> np.ndarray:
    """Pixel (u, v) = first two rows of K [x, y, 1]^T [px] (shape (2,) or (N, 2))."""
    xy = _points("xy", xy, 2)
    K = _as_K(K)
    u = K[0, 0] * xy[..., 0] + K[0, 1] * xy[..., 1] + K[0, 2]
    v = K[1, 1] * xy[..., 1] + K[1, 2]
    return np.stack([u, v], axis=-1)


def project(P_cam_m, K) -> np.ndarray:
    """Pinhole projection of camera-frame points (X, Y, Z) [m] with Z > 0 to pixels (u, v) [px]."""
    P = _points("P_cam_m", P_cam_m, 3)
    if np.any(P[..., 2] <= 0):
        raise ValueError("P_cam_m must have Z > 0 (in front of the camera)")
    return normalized_to_pixel(P[..., :2] / P[..., 2:3], K)


def back_project(uv_px, depth_m, K) -> np.ndarray:
    """3-D point P = Z K^-1 [u, v, 1]^T [m] of an (undistorted) pixel (u, v) at depth Z [m].

    `depth_m` is Z, the coordinate along the optical axis (not the distance along the ray); a scalar or
    one value per point.
    """
    xy = pixel_to_normalized(uv_px, K)
    Z = as_array("depth_m", depth_m)
    if np.any(Z <= 0):
        raise ValueError("depth_m must be > 0 (Z along the optical axis, in front of the camera)")
    Z = np.broadcast_to(Z, xy.shape[:-1]) if Z.ndim else Z
    return np.stack([xy[..., 0] * Z, xy[..., 1] * Z, Z * np.ones_like(xy[..., 0])], axis=-1)


# --------------------------------------------------------------------------------------- distortion
class Distortion(NamedTuple):
    """Brown-Conrady coefficients: radial k1, k2, k3 and tangential p1, p2 (dimensionless)."""

    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0


def _coeffs(k, p) -> tuple[float, float, float, float, float]:
    k = as_array("k (radial k1, k2, k3)", k).ravel()
    p = as_array("p (tangential p1, p2)", p).ravel()
    if k.size > 3:
        raise ValueError(f"k must hold at most 3 radial coefficients (k1, k2, k3), got {k.size}")
    if p.size not in (0, 2):
        raise ValueError(f"p must hold the 2 tangential coefficients (p1, p2), got {p.size}")
    k = np.concatenate([k, np.zeros(3 - k.size)])
    p = p if p.size else np.zeros(2)
    return float(k[0]), float(k[1]), float(k[2]), float(p[0]), float(p[1])


def distort(xy, k=(0.0, 0.0, 0.0), p=(0.0, 0.0)) -> np.ndarray:
    """Apply radial-tangential distortion to normalized coordinates (x, y) -> (x_d, y_d) (module docstring).

    `k` = (k1, k2, k3) (fewer may be given), `p` = (p1, p2). Some lecture notes write the same
    polynomial as a *correction*, x_corrected = x (1 + k1 r^2 + ...) + ..., applied to the observed point:
    that reads the coefficients as a model of distorted -> undistorted, the opposite of calibration tools
    (see :func:`undistort_pixels`).
    """
    xy = _points("xy", xy, 2)
    k1, k2, k3, p1, p2 = _coeffs(k, p)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def distortion_jacobian(xy, k=(0.0, 0.0, 0.0), p=(0.0, 0.0)) -> np.ndarray:
    """Jacobian d(x_d, y_d)/d(x, y) of :func:`distort`, shape (2, 2) or (N, 2, 2)."""
    xy = _points("xy", xy, 2)
    k1, k2, k3, p1, p2 = _coeffs(k, p)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    J = np.empty(xy.shape[:-1] + (2, 2))
    J[..., 0, 0] = radial + 2 * x * x * dradial_dr2 + 2 * p1 * y + 6 * p2 * x
    J[..., 0, 1] = 2 * x * y * dradial_dr2 + 2 * p1 * x + 2 * p2 * y
    J[..., 1, 0] = 2 * x * y * dradial_dr2 + 2 * p1 * x + 2 * p2 * y
    J[..., 1, 1] = radial + 2 * y * y * dradial_dr2 + 6 * p1 * y + 2 * p2 * x
    return J


class UndistortionError(ValueError):
    """The inverse of the distortion model did not converge (the model is not invertible there)."""


def undistort(xy_d, k=(0.0, 0.0, 0.0), p=(0.0, 0.0), *, tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """Invert :func:`distort`: the normalized point (x, y) whose distorted image is (x_d, y_d).

    Newton iteration x <- x - J(x)^-1 (distort(x) - x_d), started at x = x_d.
    Convergence check: every point must satisfy max(|distort(x) - x_d|) <= tol (normalized units,
    1e-12 by default, i.e. about 1e-9 px for a focal length of 1000 px) within `max_iter` iterations,
    and the solution must lie where the model is physically valid: radial factor
    1 + k1 r^2 + k2 r^4 + k3 r^6 > 0 and det J > 0 (the model has not folded over). Otherwise
    UndistortionError names the first failing point: far from the image centre a polynomial model can
    fold over (its Jacobian becomes singular) and has no physical inverse there.
    """
    xy_d = _points("xy_d", xy_d, 2)
    coeffs = _coeffs(k, p)
    tol = positive("tol", tol)
    flat = xy_d.reshape(-1, 2)
    x = flat.copy()
    with np.errstate(all="ignore"):  # a diverging point is reported below, not as a RuntimeWarning
        for _ in range(int(max_iter)):
            res = distort(x, coeffs[:3], coeffs[3:]) - flat
            err = np.max(np.abs(res), axis=-1)
            todo = ~(err <= tol)
            if not np.any(todo):
                break
            J = distortion_jacobian(x[todo], coeffs[:3], coeffs[3:])
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            r = res[todo]
            dx = (J[:, 1, 1] * r[:, 0] - J[:, 0, 1] * r[:, 1]) / det
            dy = (-J[:, 1, 0] * r[:, 0] + J[:, 0, 0] * r[:, 1]) / det
            x[todo] -= np.stack([dx, dy], axis=-1)
        res = distort(x, coeffs[:3], coeffs[3:]) - flat
        err = np.max(np.abs(res), axis=-1)
        k1, k2, k3 = coeffs[:3]
        r2 = np.sum(x * x, axis=-1)
        J = distortion_jacobian(x, coeffs[:3], coeffs[3:])
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        valid = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)) > 0) & (det > 0)
    bad = np.flatnonzero(~((err <= tol) & valid))
    if bad.size == 0:
        return x.reshape(xy_d.shape)
    i = int(bad[0])
    if err[i] <= tol:  # converged, but beyond the fold of the model
        raise UndistortionError(
            f"undistort found no physical inverse for {bad.size} of {len(flat)} point(s) (first: index {i}, "
            f"xy_d = {flat[i].tolist()}): the solution found lies beyond the fold of the distortion model "
            f"k={coeffs[:3]}, p={coeffs[3:]} (radial factor <= 0 or det J <= 0), i.e. no ideal point maps "
            "there; the point is outside the region where the calibration is valid")
    raise UndistortionError(
        f"undistort did not converge for {bad.size} of {len(flat)} point(s) within {max_iter} iterations "
        f"(first: index {i}, xy_d = {flat[i].tolist()}, residual {err[i]:.3g} > tol {tol:g}); the distortion "
        f"model k={coeffs[:3]}, p={coeffs[3:]} is not invertible that far from the image centre")


def distort_pixels(uv_px, K, k=(0.0, 0.0, 0.0), p=(0.0, 0.0)) -> np.ndarray:
    """Distorted pixel of an ideal pixel: normalize with K^-1, :func:`distort`, back to pixels with K."""
    return normalized_to_pixel(distort(pixel_to_normalized(uv_px, K), k, p), K)


def undistort_pixels(uv_px, K, k=(0.0, 0.0, 0.0), p=(0.0, 0.0), *, method: str = "exact",
                     tol: float = 1e-12) -> np.ndarray:
    """Undistorted pixel (u, v) [px] of an observed pixel: normalize with K^-1, undistort, back with K.

    method="exact" reads k, p as the distortion model ideal -> observed (as OpenCV, ROS `plumb_bob` and
    calibration toolboxes estimate them) and inverts it (:func:`undistort`): with such coefficients this is
    the physically undistorted point.
    method="once" applies the formula once to the observed normalized point, x_corrected = x (1 + k1 r^2
    + k2 r^4 + k3 r^6) + tangential terms, i.e. reads k, p as a correction model observed -> ideal. With
    calibrated (ideal -> observed) coefficients it moves the point the wrong way, by about twice the
    distortion: it is right only for coefficients estimated as a correction.
    """
    xy = pixel_to_normalized(uv_px, K)
    if method == "exact":
        xy_u = undistort(xy, k, p, tol=tol)
    elif method == "once":
        xy_u = distort(xy, k, p)
    else:
        raise ValueError(f"method must be 'exact' or 'once', got {method!r}")
    return normalized_to_pixel(xy_u, K)


# --------------------------------------------------------------------------------------- frames
def as_rotation(R, *, atol: float = 1e-9, name: str = "R") -> np.ndarray:
    """Return R as a (3, 3) array, or raise ValueError if it is not a rotation (R^T R = I, det R = +1)."""
    R = as_array(name, R, shape=(3, 3))
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > atol:
        raise ValueError(f"{name} is not a rotation matrix: max |R^T R - I| = {err:.3g} > {atol:g}")
    det = float(np.linalg.det(R))
    if det < 0:
        raise ValueError(f"{name} is a reflection, not a rotation (det {name} = {det:.6g}, expected +1)")
    return R


def transform(P_m, R, t_m) -> np.ndarray:
    """Rigid transform P' = R P + t [m] of points P (shape (3,) or (N, 3)); R is checked to be a rotation."""
    P = _points("P_m", P_m, 3)
    R = as_rotation(R)
    t = as_array("t_m", t_m, shape=(3,))
    return P @ R.T + t


def invert_transform(R, t_m) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of P' = R P + t: P = R^T P' - R^T t; returns (R^T, -R^T t)."""
    R = as_rotation(R)
    t = as_array("t_m", t_m, shape=(3,))
    return R.T, -R.T @ t
