"""Rotations: elementary rotations, ZYX Euler angles, their rates, quaternions (floor 1, maths).

Derived in notebooks/11_ins_and_gnss_ins.ipynb (Euler angles, their rates and gimbal lock,
quaternions); used by notebooks 10-13 and by every attitude in the kit.

The one attitude convention of the kit (aerospace / Groves / Titterton & Weston / ISO 8855 /
GTSAM ``Rot3.Ypr`` / scipy ``Rotation.from_euler("ZYX", [yaw, pitch, roll])``):

    C_b^n = R_z(psi) R_y(theta) R_x(phi)        (body -> navigation frame)

with roll phi, pitch theta, yaw psi in radians, stacked as ``att_rpy_rad = [phi, theta, psi]``.
Read right to left in the body frame: first yaw about z, then pitch about the new y, then roll
about the new x. A vector's body coordinates map to navigation coordinates as v_n = C_b^n v_b.
The frames themselves (navigation frame ENU, body x forward, y left, z up, yaw 0 = body x East,
positive counter-clockwise seen from above) are stated in course_lib.ins.

Quaternions are scalar first, q = [w, x, y, z], Hamilton product, and represent C_b^n:
R(p (x) q) = R(p) R(q).
"""
from __future__ import annotations

import math

import numpy as np

from ._validate import as_array

DEG = math.pi / 180.0
"""One degree in radians."""


class GimbalLockError(ValueError):
    """The Euler-angle kinematics are singular (pitch at +-90 deg): use the quaternion form."""


def _angle(name: str, a) -> float:
    """A finite angle [rad] as a float, or an error naming it."""
    try:
        v = float(a)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be one angle in radians (a number), got {type(a).__name__}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite angle in radians, got {v}")
    return v


def _vector3(name: str, v) -> np.ndarray:
    """A finite (3,) vector, or an error that names it and gives the shape found."""
    return as_array(name, v, shape=(3,))


def _quaternions(name: str, q) -> np.ndarray:
    """(4,) or (M, 4) finite quaternions, scalar first; none of them zero."""
    q = as_array(name, q)
    if q.ndim not in (1, 2) or q.shape[-1] != 4:
        raise ValueError(f"{name} must be a quaternion [w, x, y, z] of shape (4,) or (M, 4), got shape {q.shape}")
    norm = np.linalg.norm(q, axis=-1)
    if np.any(norm < 1e-12):
        raise ValueError(f"{name} has a zero quaternion (norm {float(np.min(norm)):.1g}): it represents no rotation")
    return q


# ---- elementary rotations and the ZYX Euler angles ---------------------------------------------
def rot_x(a: float) -> np.ndarray:
    """Elementary rotation R_x(a) about x [rad]."""
    a = _angle("a (rotation angle about x)", a)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Elementary rotation R_y(a) about y [rad]."""
    a = _angle("a (rotation angle about y)", a)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Elementary rotation R_z(a) about z [rad]."""
    a = _angle("a (rotation angle about z)", a)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def R_from_rpy(att_rpy_rad) -> np.ndarray:
    """C_b^n = R_z(psi) R_y(theta) R_x(phi) from (3,) or (M, 3) [roll, pitch, yaw] [rad].

        [[c_psi c_th,  c_psi s_th s_phi - s_psi c_phi,  c_psi s_th c_phi + s_psi s_phi],
         [s_psi c_th,  s_psi s_th s_phi + c_psi c_phi,  s_psi s_th c_phi - c_psi s_phi],
         [-s_th,       c_th s_phi,                      c_th c_phi                    ]]

    Returns (3, 3) or (M, 3, 3).
    """
    att = as_array("att_rpy_rad", att_rpy_rad)
    if att.shape[-1:] != (3,) or att.ndim > 2:
        raise ValueError(f"att_rpy_rad must have shape (3,) or (M, 3), got {att.shape}")
    a = np.atleast_2d(att)
    cf, sf = np.cos(a[:, 0]), np.sin(a[:, 0])
    ct, st = np.cos(a[:, 1]), np.sin(a[:, 1])
    cp, sp = np.cos(a[:, 2]), np.sin(a[:, 2])
    R = np.empty((a.shape[0], 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -st, ct * sf, ct * cf
    return R[0] if att.ndim == 1 else R


def rpy_from_R(R) -> np.ndarray:
    """Inverse of :func:`R_from_rpy`: [roll, pitch, yaw] [rad], pitch in [-pi/2, pi/2].

    From C_b^n = R_z R_y R_x: R[2,0] = -sin(theta), R[2,1] / R[2,2] = tan(phi), R[1,0] / R[0,0] =
    tan(psi). (3, 3) -> (3,), (M, 3, 3) -> (M, 3). At pitch +-90 deg only phi -+ psi is defined.
    """
    R = as_array("R", R)
    if R.shape[-2:] != (3, 3) or R.ndim > 3:
        raise ValueError(f"R must have shape (3, 3) or (M, 3, 3), got {R.shape}")
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def skew(v) -> np.ndarray:
    """[v]_x, the cross-product matrix: skew(a) @ b = a x b; v of shape (3,)."""
    x, y, z = _vector3("v", v)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def euler_rate_matrix(att_rpy_rad, *, min_cos_pitch: float = 1e-3) -> np.ndarray:
    """The lecture slide's matrix E^-1 with [phi_dot, theta_dot, psi_dot] = E^-1 w_b (ZYX angles):

        [[1, sin(phi) tan(theta), cos(phi) tan(theta)],
         [0, cos(phi),            -sin(phi)          ],
         [0, sin(phi)/cos(theta), cos(phi)/cos(theta)]]

    Derived with sympy from C_b^n = R_z R_y R_x in notebook 11. Raises GimbalLockError when
    |cos(theta)| < min_cos_pitch (at pitch +-90 deg roll and yaw turn about the same axis).
    """
    att = _vector3("att_rpy_rad [roll, pitch, yaw]", att_rpy_rad)
    phi, theta = float(att[0]), float(att[1])
    ct = math.cos(theta)
    if abs(ct) < min_cos_pitch:
        raise GimbalLockError(f"gimbal lock: pitch {theta / DEG:.3f} deg, |cos(pitch)| = {abs(ct):.2g} < "
                              f"{min_cos_pitch:g}; the Euler-angle rates are singular (use method='quaternion')")
    cf, sf, tt = math.cos(phi), math.sin(phi), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def euler_rates(att_rpy_rad, omega_body_radps, *, min_cos_pitch: float = 1e-3) -> np.ndarray:
    """Euler-angle rates [phi_dot, theta_dot, psi_dot] [rad/s] from the body rate w_b [rad/s]:
    euler_rate_matrix(att) @ w_b, i.e.

        phi_dot   = w_x + (sin phi w_y + cos phi w_z) tan theta
        theta_dot = cos phi w_y - sin phi w_z
        psi_dot   = (sin phi w_y + cos phi w_z) / cos theta

    Raises GimbalLockError near pitch +-90 deg (see euler_rate_matrix).
    """
    w_b = _vector3("omega_body_radps", omega_body_radps)
    return euler_rate_matrix(att_rpy_rad, min_cos_pitch=min_cos_pitch) @ w_b


# ---- quaternions: q = [w, x, y, z], scalar first, representing C_b^n ---------------------------
def quat_multiply(p, q) -> np.ndarray:
    """Hamilton product p (x) q of scalar-first quaternions, R(p (x) q) = R(p) R(q); (4,) or (M, 4)
    (broadcast)."""
    p, q = _quaternions("p", p), _quaternions("q", q)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def quat_from_rotvec(rotvec) -> np.ndarray:
    """exp of a rotation vector theta*u [rad]: q = [cos(theta/2), sin(theta/2) u]."""
    rx, ry, rz = (float(r) for r in _vector3("rotvec [rad]", rotvec))
    return np.array(quat_exp_fast(rx, ry, rz))


def quat_to_R(q) -> np.ndarray:
    """Rotation matrix of a quaternion (normalised first): (4,) -> (3, 3), (M, 4) -> (M, 3, 3)."""
    q = _quaternions("q", q)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3))


def rpy_from_quat(q) -> np.ndarray:
    """rpy_from_R(quat_to_R(q)) for unit quaternions (4,) or (M, 4), without forming R."""
    q = _quaternions("q", q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    theta = -np.arcsin(np.clip(2 * (x * z - w * y), -1.0, 1.0))
    phi = np.arctan2(2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    psi = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def quat_from_R(R) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method: largest pivot first)."""
    R = as_array("R", R, shape=(3, 3))
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_from_rpy(att_rpy_rad) -> np.ndarray:
    """Quaternion of R_z(psi) R_y(theta) R_x(phi): q_z(psi) (x) q_y(theta) (x) q_x(phi), w >= 0."""
    phi, theta, psi = (0.5 * float(a) for a in _vector3("att_rpy_rad [roll, pitch, yaw]", att_rpy_rad))
    qx = (math.cos(phi), math.sin(phi), 0.0, 0.0)
    qy = (math.cos(theta), 0.0, math.sin(theta), 0.0)
    qz = (math.cos(psi), 0.0, 0.0, math.sin(psi))
    q = quat_multiply(quat_multiply(qz, qy), qx)
    return q if q[0] >= 0 else -q


# ---- scalar forms for inner loops (tuples in, tuples out, no validation) ------------------------
def quat_multiply_fast(a, b) -> tuple:
    """Hamilton product of two 4-tuples (the INS inner loop runs it at the IMU rate)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_exp_fast(rx: float, ry: float, rz: float) -> tuple:
    """Quaternion of the rotation vector (rx, ry, rz) [rad] as a 4-tuple."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    k = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), k * rx, k * ry, k * rz)


def quat_rotate_fast(q, v) -> tuple:
    """R(q) v for a unit 4-tuple q and a 3-tuple v: v + 2 w (u x v) + 2 u x (u x v)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


# ---- SO(3) exponential and logarithm maps (Lie algebra so(3) = rotation vectors) ----------------
# Each takes one rotation vector (3,) (a fast scalar path, used at the IMU rate) or a stack (..., 3).
def _so3_coeffs(t2):
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 for t^2 = |phi|^2 (Taylor near 0)."""
    if np.ndim(t2) == 0:
        if t2 < 1e-8:
            return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
        t = math.sqrt(t2)
        s, c = math.sin(t), math.cos(t)
        return s / t, (1.0 - c) / t2, (t - s) / (t2 * t)
    small = t2 < 1e-8
    t2s = np.where(small, 1.0, t2)
    t = np.sqrt(t2s)
    s, c = np.sin(t), np.cos(t)
    return (np.where(small, 1.0 - t2 / 6.0, s / t), np.where(small, 0.5 - t2 / 24.0, (1.0 - c) / t2s),
            np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - s) / (t2s * t)))


def skew_stack(v) -> np.ndarray:
    """[v]_x for a stack of vectors (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return K


def _poly(p, c1, c2, sign=1.0):
    """I + c1 [p]_x + c2 [p]_x^2 for one vector or a stack."""
    p = np.asarray(p, dtype=float)
    K = skew(p) if p.ndim == 1 else skew_stack(p)
    c1, c2 = np.asarray(c1)[..., None, None], np.asarray(c2)[..., None, None]
    return np.eye(3) + sign * c1 * K + c2 * (K @ K)


def so3_exp(phi) -> np.ndarray:
    """Exp(phi) = I + a [phi]_x + b [phi]_x^2 (Rodrigues), phi a rotation vector [rad] (..., 3) -> (..., 3, 3)."""
    p = np.asarray(phi, dtype=float)
    a, b, _ = _so3_coeffs(np.sum(p * p, -1) if p.ndim > 1 else float(p @ p))
    return _poly(p, a, b)


def so3_log(R) -> np.ndarray:
    """Log(R): the rotation vector phi [rad] with Exp(phi) = R, |phi| <= pi, (..., 3, 3) -> (..., 3)."""
    R = np.asarray(R, dtype=float)
    if R.ndim > 2:
        Rs = R.reshape(-1, 3, 3)
        c = np.clip(0.5 * (np.trace(Rs, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
        v = 0.5 * np.stack([Rs[:, 2, 1] - Rs[:, 1, 2], Rs[:, 0, 2] - Rs[:, 2, 0], Rs[:, 1, 0] - Rs[:, 0, 1]], -1)
        s2 = np.sum(v * v, -1)
        t = np.arctan2(np.sqrt(s2), c)
        small = c > 1.0 - 1e-6
        k = np.where(small, 1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0, t / np.where(small, 1.0, np.sin(t)))
        out = v * k[:, None]
        for i in np.flatnonzero(c <= -0.99):  # near pi: the single-matrix path
            out[i] = so3_log(Rs[i])
        return out.reshape(R.shape[:-2] + (3,))
    c = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if c > 1.0 - 1e-6:  # small angle: sin t / t from the Taylor series of the vee part
        s2 = float(v @ v)
        return v * (1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0)
    t = math.atan2(float(np.linalg.norm(v)), c)  # atan2, not acos: accurate near 0 and pi
    if c > -0.99:
        return v * (t / math.sin(t))
    # near pi: axis from the symmetric part, sign from the antisymmetric part
    B = 0.5 * (R + R.T) - c * np.eye(3)
    k = int(np.argmax(np.diag(B)))
    axis = B[k] / math.sqrt(max(B[k, k], 1e-300))
    if axis @ v < 0:
        axis = -axis
    axis /= np.linalg.norm(axis)
    return axis * t


def so3_right_jacobian(phi) -> np.ndarray:
    """J_r(phi) = I - b [phi]_x + c [phi]_x^2, with Exp(phi + d) ~ Exp(phi) Exp(J_r(phi) d); (..., 3)."""
    p = np.asarray(phi, dtype=float)
    _, b, c = _so3_coeffs(np.sum(p * p, -1) if p.ndim > 1 else float(p @ p))
    return _poly(p, b, c, sign=-1.0)


def so3_right_jacobian_inv(phi) -> np.ndarray:
    """J_r(phi)^-1 = I + [phi]_x / 2 + (1/t^2 - (1 + cos t) / (2 t sin t)) [phi]_x^2, t = |phi|; (..., 3)."""
    p = np.asarray(phi, dtype=float)
    if p.ndim == 1:
        t2 = float(p @ p)
        if t2 < 1e-8:
            e = 1.0 / 12.0 + t2 / 720.0
        else:
            t = math.sqrt(t2)
            e = 1.0 / t2 - (1.0 + math.cos(t)) / (2.0 * t * math.sin(t))
    else:
        t2 = np.sum(p * p, -1)
        small = t2 < 1e-8
        t2s = np.where(small, 1.0, t2)
        t = np.sqrt(t2s)
        e = np.where(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / t2s - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    return _poly(p, 0.5, e)
