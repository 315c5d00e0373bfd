"""Inertial sensors, their calibration, and strapdown INS mechanization (floor 2).

Derived in notebooks/10_imu_errors_and_calibration.ipynb (error model, calibration, temperature)
and notebooks/11_ins_and_gnss_ins.ipynb (mechanization, drift, GNSS/INS).

Frames and the simplifications made here (say them to students, they matter on real data):
  * navigation frame n: a local ENU frame fixed at the scenario's origin, treated as inertial
    (flat Earth): no Earth rotation, no transport rate, no curvature. Over a few km and minutes
    this costs nothing for the consumer MEMS unit (Earth rate 15 deg/h is below its 18 deg/h bias
    instability); a tactical unit (about 1 deg/h) would see the Earth rate on real data. The
    course's synthetic IMU streams are generated with the same model, so for them it is exact.
  * gravity constant over the area: g_n = [0, 0, -g] with g the normal gravity at the origin
    (:func:`normal_gravity`, Somigliana) or the standard 9.80665 m/s^2.
  * body frame b: x forward, y left, z up. Attitude (roll phi, pitch theta, yaw psi) with the
    body->local rotation of the lecture  R = R_X(phi) R_Y(theta) R_Z(psi); yaw 0 = body x East,
    positive counter-clockwise seen from above.

IMU measurement model (the lecture's a_meas = a + R g + b_a + n_a, w_meas = w + b_w + n_w, with
scale factors and misalignment added):

    f_meas = M_a f + b_a(t) + n_a,     f = R^T (a_n - g_n)   specific force in the body frame
    w_meas = M_g w + b_g(t) + n_g,     w  body angular rate
    M = I + [[s_x, m_xy, m_xz], [m_yx, s_y, m_yz], [m_zx, m_zy, s_z]]   (s: scale, m: misalignment)
    b(t) = b_0 + random walk,  n: white noise of density N (sigma per sample N sqrt(rate))

A static, level accelerometer therefore reads f = [0, 0, +g] (it feels the floor pushing up).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import lsq
from ._validate import as_array, as_vector, positive

G0_MPS2 = 9.80665
"""Standard gravity [m/s^2]."""
DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0
"""One degree per hour in rad/s (gyro bias unit of datasheets)."""
MICRO_G = 1e-6 * G0_MPS2
"""One micro-g in m/s^2 (accelerometer bias unit of datasheets)."""


class GimbalLockError(ValueError):
    """The Euler-angle kinematics are singular (pitch at +-90 deg): use the quaternion form."""


# ------------------------------------------------------------------------------------------------
# gravity and rotations
# ------------------------------------------------------------------------------------------------
def normal_gravity(lat_deg: float, h_m: float = 0.0) -> float:
    """Normal gravity of WGS-84 [m/s^2] (Somigliana formula with the free-air height term).

    g(lat, h) = 9.7803253359 (1 + 0.00193185265241 sin^2 lat) / sqrt(1 - 0.00669437999013 sin^2 lat)
                - 3.086e-6 h
    """
    s2 = math.sin(float(lat_deg) * DEG) ** 2
    g0 = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / math.sqrt(1.0 - 0.00669437999013 * s2)
    return g0 - 3.086e-6 * float(h_m)


def rot_x(a: float) -> np.ndarray:
    """Elementary rotation R_X(a) about x [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """Elementary rotation R_Y(a) about y [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """Elementary rotation R_Z(a) about z [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def R_from_rpy(att_rpy_rad) -> np.ndarray:
    """Body->local rotation R = R_X(phi) R_Y(theta) R_Z(psi) from (3,) or (M, 3) [rad] -> (3,3)/(M,3,3)."""
    att = as_array("att_rpy_rad", att_rpy_rad)
    if att.shape[-1:] != (3,) or att.ndim > 2:
        raise ValueError(f"att_rpy_rad must have shape (3,) or (M, 3), got {att.shape}")
    a = np.atleast_2d(att)
    cf, sf = np.cos(a[:, 0]), np.sin(a[:, 0])
    ct, st = np.cos(a[:, 1]), np.sin(a[:, 1])
    cp, sp = np.cos(a[:, 2]), np.sin(a[:, 2])
    R = np.empty((a.shape[0], 3, 3))
    # R_Y R_Z rows, then rows 1 and 2 mixed by R_X
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = ct * cp, -ct * sp, st
    r1 = np.stack([sp, cp, np.zeros_like(cp)], axis=-1)
    r2 = np.stack([-st * cp, st * sp, ct], axis=-1)
    R[:, 1, :] = cf[:, None] * r1 - sf[:, None] * r2
    R[:, 2, :] = sf[:, None] * r1 + cf[:, None] * r2
    return R[0] if att.ndim == 1 else R


def rpy_from_R(R) -> np.ndarray:
    """Inverse of :func:`R_from_rpy`: (roll, pitch, yaw) [rad] with pitch in [-pi/2, pi/2].

    From R = R_X(phi) R_Y(theta) R_Z(psi): R[0,2] = sin(theta), R[0,1] = -cos(theta) sin(psi),
    R[0,0] = cos(theta) cos(psi), R[1,2] = -sin(phi) cos(theta), R[2,2] = cos(phi) cos(theta).
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (3, 3) or (M, 3, 3), got {R.shape}")
    theta = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    psi = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    phi = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    return np.stack([phi, theta, psi], axis=-1)


def skew(v) -> np.ndarray:
    """[v]_x, the cross-product matrix: skew(a) @ b = a x b."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def euler_rates(att_rpy_rad, omega_body_radps, *, min_cos_pitch: float = 1e-3) -> np.ndarray:
    """Euler-angle rates [phi_dot, theta_dot, psi_dot] [rad/s] from the body rate w [rad/s].

    For R = R_X(phi) R_Y(theta) R_Z(psi), w = E [phi_dot, theta_dot, psi_dot] with
    E = [(R_Y R_Z)^T e_x, R_Z^T e_y, e_z], whose inverse (derived with sympy in notebook 11) is

        phi_dot   = (cos psi w_x - sin psi w_y) / cos theta
        theta_dot =  sin psi w_x + cos psi w_y
        psi_dot   =  w_z - tan theta (cos psi w_x - sin psi w_y)

    det E = cos theta: at pitch +-90 deg roll and yaw rotate about the same axis (gimbal lock) and
    the rates are undefined. Raises GimbalLockError when |cos theta| < min_cos_pitch.
    """
    phi, theta, psi = (float(a) for a in att_rpy_rad)
    wx, wy, wz = (float(w) for w in omega_body_radps)
    ct = math.cos(theta)
    if abs(ct) < min_cos_pitch:
        raise GimbalLockError(f"gimbal lock: pitch {theta / DEG:.3f} deg, |cos(pitch)| = {abs(ct):.2g} < "
                              f"{min_cos_pitch:g}; the Euler-angle rates are singular (use method='quaternion')")
    cp, sp = math.cos(psi), math.sin(psi)
    u = cp * wx - sp * wy
    return np.array([u / ct, sp * wx + cp * wy, wz - math.tan(theta) * u])


# ---- quaternions: q = [w, x, y, z], body->local, scalar first ----------------------------------
def quat_multiply(p, q) -> np.ndarray:
    """Hamilton product p (x) q of scalar-first quaternions: R(p (x) q) = R(p) R(q)."""
    return np.array(_qmul(p, q))


def quat_from_rotvec(rotvec) -> np.ndarray:
    """exp of a rotation vector theta*u [rad]: q = [cos(theta/2), sin(theta/2) u]."""
    rx, ry, rz = (float(r) for r in rotvec)
    return np.array(_qexp(rx, ry, rz))


def quat_to_R(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (normalised first)."""
    q = np.asarray(q, dtype=float)
    return _quat_to_R_unit(q / math.sqrt(float(q @ q)))


def _quat_to_R_unit(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _rpy_from_quat(q) -> np.ndarray:
    """rpy_from_R(quat_to_R(q)) for a unit quaternion, with scalar arithmetic (used every INS step)."""
    w, x, y, z = q
    r02 = 2 * (x * z + w * y)
    theta = math.asin(max(-1.0, min(1.0, r02)))
    psi = math.atan2(-2 * (x * y - w * z), 1 - 2 * (y * y + z * z))
    phi = math.atan2(-2 * (y * z - w * x), 1 - 2 * (x * x + y * y))
    return np.array([phi, theta, psi])


def quat_from_R(R) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method: largest pivot first)."""
    R = as_array("R", R, shape=(3, 3))
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    pivots = [tr, R[0, 0], R[1, 1], R[2, 2]]
    k = int(np.argmax(pivots))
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
    """Quaternion of R_X(phi) R_Y(theta) R_Z(psi): q_X(phi) (x) q_Y(theta) (x) q_Z(psi)."""
    phi, theta, psi = (0.5 * float(a) for a in att_rpy_rad)
    qx = (math.cos(phi), math.sin(phi), 0.0, 0.0)
    qy = (math.cos(theta), 0.0, math.sin(theta), 0.0)
    qz = (math.cos(psi), 0.0, 0.0, math.sin(psi))
    q = quat_multiply(quat_multiply(qx, qy), qz)
    return q if q[0] >= 0 else -q


# ------------------------------------------------------------------------------------------------
# IMU description and error model
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImuErrors:
    """The deterministic errors of one particular unit (what calibration estimates).

    b_accel_mps2 (3,) and b_gyro_radps (3,): turn-on biases b_0; M_accel, M_gyro (3, 3):
    I + scale factors on the diagonal + misalignments off it (dimensionless).
    """

    b_accel_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_gyro_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    M_accel: np.ndarray = field(default_factory=lambda: np.eye(3))
    M_gyro: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self):
        object.__setattr__(self, "b_accel_mps2", as_vector("b_accel_mps2", self.b_accel_mps2, 3))
        object.__setattr__(self, "b_gyro_radps", as_vector("b_gyro_radps", self.b_gyro_radps, 3))
        object.__setattr__(self, "M_accel", as_array("M_accel", self.M_accel, shape=(3, 3)))
        object.__setattr__(self, "M_gyro", as_array("M_gyro", self.M_gyro, shape=(3, 3)))

    @staticmethod
    def from_scale_misalignment(scale=(0, 0, 0), misalignment=None) -> np.ndarray:
        """M = I + diag(s) + off-diagonal misalignments m_ij (a (3,3) array whose diagonal is ignored)."""
        M = np.eye(3) + np.diag(as_vector("scale", scale, 3))
        if misalignment is not None:
            m = as_array("misalignment", misalignment, shape=(3, 3))
            M += m - np.diag(np.diag(m))
        return M


@dataclass(frozen=True)
class Imu:
    """Error statistics of a class of IMU (datasheet values, SI units).

    accel_noise_density   velocity random walk N_a [m/s^2/sqrt(Hz)]  (datasheet: ug/sqrt(Hz))
    gyro_noise_density    angle random walk N_g [rad/s/sqrt(Hz)]     (datasheet: deg/s/sqrt(Hz))
    accel_bias_instability_mps2, gyro_bias_instability_radps: in-run bias stability (Allan floor);
        modelled as a bias random walk that wanders by this amount (1 sigma) over bias_tau_s:
        density K = instability / sqrt(bias_tau_s)  [unit/sqrt(s)]
    accel_bias_sigma_mps2, gyro_bias_sigma_radps: turn-on (run-to-run) bias, 1 sigma
    accel_scale_sigma, gyro_scale_sigma: scale-factor error, 1 sigma (dimensionless; 1e-3 = 1000 ppm)
    accel_misalign_sigma_rad, gyro_misalign_sigma_rad: axis misalignment, 1 sigma [rad]
    """

    name: str
    accel_noise_density: float
    gyro_noise_density: float
    accel_bias_instability_mps2: float
    gyro_bias_instability_radps: float
    accel_bias_sigma_mps2: float
    gyro_bias_sigma_radps: float
    accel_scale_sigma: float
    gyro_scale_sigma: float
    accel_misalign_sigma_rad: float
    gyro_misalign_sigma_rad: float
    bias_tau_s: float = 300.0

    def __post_init__(self):
        for f in ("accel_noise_density", "gyro_noise_density", "accel_bias_instability_mps2",
                  "gyro_bias_instability_radps", "accel_bias_sigma_mps2", "gyro_bias_sigma_radps",
                  "accel_scale_sigma", "gyro_scale_sigma", "accel_misalign_sigma_rad",
                  "gyro_misalign_sigma_rad"):
            v = float(getattr(self, f))
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"Imu.{f} must be a non-negative number, got {getattr(self, f)!r}")
        positive("Imu.bias_tau_s", self.bias_tau_s)

    @property
    def accel_bias_rw(self) -> float:
        """Accelerometer bias random-walk density K_a [m/s^2/sqrt(s)]."""
        return self.accel_bias_instability_mps2 / math.sqrt(self.bias_tau_s)

    @property
    def gyro_bias_rw(self) -> float:
        """Gyro bias random-walk density K_g [rad/s/sqrt(s)]."""
        return self.gyro_bias_instability_radps / math.sqrt(self.bias_tau_s)

    def draw_errors(self, rng: np.random.Generator) -> ImuErrors:
        """Draw one unit's turn-on biases, scale factors and misalignments from these statistics."""
        def matrix(s_scale, s_mis):
            return np.eye(3) + np.diag(rng.normal(0, s_scale, 3)) + (1 - np.eye(3)) * rng.normal(0, s_mis, (3, 3))
        return ImuErrors(b_accel_mps2=rng.normal(0, self.accel_bias_sigma_mps2, 3),
                         b_gyro_radps=rng.normal(0, self.gyro_bias_sigma_radps, 3),
                         M_accel=matrix(self.accel_scale_sigma, self.accel_misalign_sigma_rad),
                         M_gyro=matrix(self.gyro_scale_sigma, self.gyro_misalign_sigma_rad))

    def without_noise(self) -> "Imu":
        """The same unit with white noise and bias random walk removed (deterministic errors only)."""
        return replace(self, name=self.name + " (noise-free)", accel_noise_density=0.0,
                       gyro_noise_density=0.0, accel_bias_instability_mps2=0.0, gyro_bias_instability_radps=0.0)

    @classmethod
    def consumer_mems(cls) -> "Imu":
        """A consumer/industrial MEMS unit of the Xsens MTi-10 class (datasheet-like values).

        gyro: noise density 0.03 deg/s/sqrt(Hz), in-run bias stability 18 deg/h, turn-on bias
        0.1 deg/s, scale 0.1 %, misalignment 0.1 deg; accelerometer: noise density 80 ug/sqrt(Hz),
        in-run bias stability 40 ug, turn-on bias 5 mg, scale 0.1 %, misalignment 0.1 deg.
        """
        return cls(name="consumer MEMS (MTi-10 class)",
                   accel_noise_density=80 * MICRO_G, gyro_noise_density=0.03 * DEG,
                   accel_bias_instability_mps2=40 * MICRO_G, gyro_bias_instability_radps=18 * DEG_PER_H,
                   accel_bias_sigma_mps2=5e-3 * G0_MPS2, gyro_bias_sigma_radps=0.1 * DEG,
                   accel_scale_sigma=1e-3, gyro_scale_sigma=1e-3,
                   accel_misalign_sigma_rad=0.1 * DEG, gyro_misalign_sigma_rad=0.1 * DEG)

    @classmethod
    def tactical(cls) -> "Imu":
        """A tactical-grade unit (ring-laser / fibre-optic gyro class, datasheet-like values).

        gyro: angle random walk 0.125 deg/sqrt(h) (= 0.0021 deg/s/sqrt(Hz)), bias stability 1 deg/h,
        turn-on bias 1 deg/h, scale 150 ppm, misalignment 0.1 mrad; accelerometer: 50 ug/sqrt(Hz),
        bias stability 50 ug, turn-on bias 1 mg, scale 300 ppm, misalignment 0.1 mrad.
        """
        return cls(name="tactical grade",
                   accel_noise_density=50 * MICRO_G, gyro_noise_density=0.125 * DEG / 60.0,
                   accel_bias_instability_mps2=50 * MICRO_G, gyro_bias_instability_radps=1 * DEG_PER_H,
                   accel_bias_sigma_mps2=1e-3 * G0_MPS2, gyro_bias_sigma_radps=1 * DEG_PER_H,
                   accel_scale_sigma=300e-6, gyro_scale_sigma=150e-6,
                   accel_misalign_sigma_rad=1e-4, gyro_misalign_sigma_rad=1e-4)

    @classmethod
    def ideal(cls) -> "Imu":
        """A perfect IMU (no errors at all): for tests and for isolating one error at a time."""
        return cls(name="ideal", accel_noise_density=0.0, gyro_noise_density=0.0,
                   accel_bias_instability_mps2=0.0, gyro_bias_instability_radps=0.0,
                   accel_bias_sigma_mps2=0.0, gyro_bias_sigma_radps=0.0, accel_scale_sigma=0.0,
                   gyro_scale_sigma=0.0, accel_misalign_sigma_rad=0.0, gyro_misalign_sigma_rad=0.0)


@dataclass
class ImuMeasurements:
    """An IMU stream of M samples (contract 3).

    t_s (M,) [s]; f_body_mps2 (M, 3) measured specific force; omega_body_radps (M, 3) measured rate;
    truth (for evaluation only): bias_accel_mps2 (M, 3), bias_gyro_radps (M, 3) the biases at each
    sample, errors the unit's ImuErrors, truth_f_body_mps2 / truth_omega_body_radps the error-free
    values; g_mps2 the gravity used to simulate (the INS uses the same).
    """

    t_s: np.ndarray
    f_body_mps2: np.ndarray
    omega_body_radps: np.ndarray
    bias_accel_mps2: np.ndarray
    bias_gyro_radps: np.ndarray
    errors: ImuErrors
    truth_f_body_mps2: np.ndarray
    truth_omega_body_radps: np.ndarray
    g_mps2: float = G0_MPS2
    imu: Imu | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t_s)))


def apply_error_model(f_true_mps2, omega_true_radps, imu: Imu, errors: ImuErrors, dt_s: float,
                      rng: np.random.Generator | None):
    """The measurement model on M samples taken every dt_s: return (f_meas, w_meas, b_a(t), b_g(t)).

    f_meas = M_a f + b_a(t) + n_a,  w_meas = M_g w + b_g(t) + n_g, with n ~ N(0, N^2 / dt) per sample
    and b(t_k) = b_0 + sum of N(0, K^2 dt) steps (random walk, b(t_0) = b_0).
    rng may be None only for an IMU without noise and random walk.
    """
    f = as_array("f_true_mps2", f_true_mps2, shape=(None, 3))
    w = as_array("omega_true_radps", omega_true_radps, shape=(f.shape[0], 3))
    dt = positive("dt_s", dt_s)
    m = f.shape[0]
    noisy = (imu.accel_noise_density, imu.gyro_noise_density, imu.accel_bias_rw, imu.gyro_bias_rw)
    if rng is None and any(noisy):
        raise ValueError(f"rng is needed: the IMU {imu.name!r} has noise or bias random walk")

    def walk(b0, K):
        if K == 0.0:
            return np.tile(b0, (m, 1))
        steps = rng.normal(0.0, K * math.sqrt(dt), (m, 3))
        steps[0] = 0.0
        return b0 + np.cumsum(steps, axis=0)

    def white(N):
        return np.zeros((m, 3)) if N == 0.0 else rng.normal(0.0, N / math.sqrt(dt), (m, 3))

    b_a = walk(errors.b_accel_mps2, imu.accel_bias_rw)
    b_g = walk(errors.b_gyro_radps, imu.gyro_bias_rw)
    f_meas = f @ errors.M_accel.T + b_a + white(imu.accel_noise_density)
    w_meas = w @ errors.M_gyro.T + b_g + white(imu.gyro_noise_density)
    return f_meas, w_meas, b_a, b_g


def specific_force_body(acc_enu_mps2, att_rpy_rad, g_mps2: float = G0_MPS2) -> np.ndarray:
    """f = R^T (a_n - g_n), g_n = [0, 0, -g]: what an ideal accelerometer reads [m/s^2], (M, 3)."""
    a = as_array("acc_enu_mps2", acc_enu_mps2, shape=(None, 3))
    R = R_from_rpy(as_array("att_rpy_rad", att_rpy_rad, shape=(a.shape[0], 3)))
    return np.einsum("kji,kj->ki", R, a + np.array([0.0, 0.0, g_mps2]))


def _uniform_dt(t_s, name="t_s") -> float:
    t = as_vector(name, t_s)
    if t.shape[0] < 2:
        raise ValueError(f"{name} needs at least 2 samples, got {t.shape[0]}")
    d = np.diff(t)
    if np.any(d <= 0):
        raise ValueError(f"{name} must be strictly increasing (first bad step at index {int(np.argmax(d <= 0))})")
    dt = float(np.median(d))
    if np.max(np.abs(d - dt)) > 1e-6 * dt + 1e-9:
        raise ValueError(f"{name} must be uniformly sampled: steps range from {d.min():.6g} to {d.max():.6g} s")
    return dt


def simulate_imu(traj, imu: Imu, rng: np.random.Generator | None, *, errors: ImuErrors | None = None,
                 g_mps2: float | None = None) -> ImuMeasurements:
    """Simulate the IMU stream of `imu` riding on a trajectory (contract 3).

    traj: a course_lib.scenarios.Trajectory (or anything with t_s (M,), acc_enu_mps2 (M, 3),
    att_rpy_rad (M, 3), omega_body_radps (M, 3) and optionally origin_lla), uniformly sampled at the
    IMU rate (Scenario.trajectory_at(100.0)). errors: this unit's deterministic errors (default:
    drawn from imu with rng, so the same seed gives the same unit). g_mps2: default normal gravity
    at traj.origin_lla (9.80665 when the trajectory has no origin). Earth rotation is not added to
    the gyro readings (flat-Earth model, module docstring).
    """
    dt = _uniform_dt(traj.t_s, "trajectory t_s")
    m = np.asarray(traj.t_s).shape[0]
    acc = as_array("trajectory acc_enu_mps2", traj.acc_enu_mps2, shape=(m, 3))
    att = as_array("trajectory att_rpy_rad", traj.att_rpy_rad, shape=(m, 3))
    w_true = as_array("trajectory omega_body_radps", traj.omega_body_radps, shape=(m, 3))
    if g_mps2 is None:
        origin = getattr(traj, "origin_lla", None)
        g_mps2 = normal_gravity(origin[0], origin[2]) if origin is not None else G0_MPS2
    if errors is None:
        if rng is None:
            raise ValueError("rng is needed to draw the unit's errors (or pass errors=ImuErrors(...))")
        errors = imu.draw_errors(rng)
    f_true = specific_force_body(acc, att, g_mps2)
    f_meas, w_meas, b_a, b_g = apply_error_model(f_true, w_true, imu, errors, dt, rng)
    return ImuMeasurements(t_s=np.array(traj.t_s, dtype=float), f_body_mps2=f_meas, omega_body_radps=w_meas,
                           bias_accel_mps2=b_a, bias_gyro_radps=b_g, errors=errors,
                           truth_f_body_mps2=f_true, truth_omega_body_radps=w_true.copy(),
                           g_mps2=float(g_mps2), imu=imu)


def correct_imu(f_meas_mps2, omega_meas_radps, *, b_accel_mps2=None, b_gyro_radps=None,
                M_accel=None, M_gyro=None):
    """Undo the deterministic errors: f = M_a^{-1} (f_meas - b_a), w = M_g^{-1} (w_meas - b_g).

    Works on (3,) or (M, 3) arrays; missing corrections are skipped. Returns (f, w).
    """
    f = np.asarray(f_meas_mps2, dtype=float)
    w = np.asarray(omega_meas_radps, dtype=float)
    if b_accel_mps2 is not None:
        f = f - np.asarray(b_accel_mps2, dtype=float)
    if b_gyro_radps is not None:
        w = w - np.asarray(b_gyro_radps, dtype=float)
    if M_accel is not None:
        f = np.linalg.solve(np.asarray(M_accel, dtype=float), f.T).T
    if M_gyro is not None:
        w = np.linalg.solve(np.asarray(M_gyro, dtype=float), w.T).T
    return f, w


# ------------------------------------------------------------------------------------------------
# calibration
# ------------------------------------------------------------------------------------------------
SIX_POSITIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
"""The six static orientations: which body axis points up."""


def orientation_reference(labels, magnitude: float) -> np.ndarray:
    """Reference vectors (n, 3) for orientation labels: '+x' up -> [magnitude, 0, 0], '-z' -> [0, 0, -magnitude].

    For accelerometers magnitude = g (a static sensor reads +g on the axis pointing up); for a
    turntable magnitude = the table rate (positive = counter-clockwise seen from above).
    """
    axes = {"x": 0, "y": 1, "z": 2}
    out = np.zeros((len(labels), 3))
    for i, lab in enumerate(labels):
        if not (isinstance(lab, str) and len(lab) == 2 and lab[0] in "+-" and lab[1] in axes):
            raise ValueError(f"orientation {i} must be one of {SIX_POSITIONS}, got {lab!r}")
        out[i, axes[lab[1]]] = magnitude if lab[0] == "+" else -magnitude
    return out


@dataclass
class SensorCalibration:
    """Estimated y = M u + b of a sensor triad: M (3, 3), b (3,), covariance Sigma_x (12, 12) of
    x = [M row 0, M row 1, M row 2, b] (row-major M, then b), residuals (n, 3), cost and dof of the LS."""

    M: np.ndarray
    b: np.ndarray
    Sigma_x: np.ndarray
    residuals: np.ndarray
    cost: float
    dof: int

    @property
    def x(self) -> np.ndarray:
        return np.concatenate([self.M.ravel(), self.b])

    @property
    def scale(self) -> np.ndarray:
        """Scale-factor errors s (diagonal of M - I)."""
        return np.diag(self.M) - 1.0

    @property
    def sigma_b(self) -> np.ndarray:
        return np.sqrt(np.diag(self.Sigma_x)[9:])


def _average_readings(name: str, readings, n_ref: int, sigma):
    """(n, 3) readings or (n, k, 3) raw samples -> averaged (n, 3) and their variances (n, 3) or None."""
    y = as_array(name, readings)
    if y.ndim not in (2, 3) or y.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (n, 3) (averaged) or (n, samples, 3) (raw), got {y.shape}")
    if y.shape[0] != n_ref:
        raise ValueError(f"{name} has {y.shape[0]} orientations/positions, but {n_ref} reference "
                         f"orientations were given: one reading block per orientation is expected")
    if y.ndim == 3:
        k = y.shape[1]
        if k < 2 and sigma is None:
            raise ValueError(f"{name} has {k} sample per orientation: at least 2 are needed to estimate "
                             f"the noise (or pass sigma)")
        var = (np.full((n_ref, 3), float(sigma) ** 2 / k) if sigma is not None
               else y.var(axis=1, ddof=1) / k)
        return y.mean(axis=1), var
    var = None if sigma is None else np.full((n_ref, 3), float(sigma) ** 2)
    return y, var


def calibrate_linear_triad(reference, readings, *, sigma=None, name: str = "readings") -> SensorCalibration:
    """Least-squares estimate of the 12 unknowns of y = M u + b from n known inputs u_i.

    reference (n, 3): the true inputs u_i; readings (n, 3) averaged or (n, k, 3) raw samples; sigma:
    per-sample noise [unit] (default: estimated from the raw samples' spread; None with averaged
    readings = unweighted). Each reading gives three rows y_ij = [u_i^T, 1] [M_j., b_j] of
    z = H x, solved with course_lib.lsq.solve. Needs the [u_i, 1] to span 4-D (e.g. each axis up
    and down): otherwise a ValueError says which unknowns are not observable.
    """
    u = as_array("reference", reference, shape=(None, 3))
    n = u.shape[0]
    y, var = _average_readings(name, readings, n, sigma)
    H = np.zeros((3 * n, 12))
    for j in range(3):                       # row (i, j) of z: axis j of reading i
        H[j::3, 3 * j:3 * j + 3] = u
        H[j::3, 9 + j] = 1.0
    z = y.ravel()
    try:
        res = lsq.solve(H, z, None if var is None else var.ravel())
    except lsq.RankDeficientError:
        rank = np.linalg.matrix_rank(np.column_stack([u, np.ones(n)]))
        raise ValueError(f"{name}: the {n} reference orientations do not determine the 12 unknowns "
                         f"(rank {rank} of 4 per axis): each axis must be excited in both directions, "
                         f"e.g. all six positions {SIX_POSITIONS}") from None
    x = res.x
    return SensorCalibration(M=x[:9].reshape(3, 3), b=x[9:], Sigma_x=res.Sigma_x,
                             residuals=res.residuals.reshape(n, 3), cost=res.cost, dof=res.dof)


def _check_labels(labels, required=SIX_POSITIONS):
    labels = tuple(labels)
    orientation_reference(labels, 1.0)           # each label valid
    missing = [r for r in required if r not in labels]
    if missing:
        raise ValueError(f"orientations {missing} are missing: the six-position method needs each axis "
                         f"up and down {SIX_POSITIONS}, got {labels}")
    return labels


def six_position_calibration(readings_mps2, orientations=SIX_POSITIONS, *, g_mps2: float = G0_MPS2,
                             sigma_mps2=None) -> SensorCalibration:
    """Six-position accelerometer calibration: the 12 unknowns (M_a, b_a) by least squares.

    readings_mps2: (6, 3) averaged or (6, k, 3) raw static readings, one block per orientation in
    `orientations` (labels '+x', '-x', ... = the body axis pointing up; reference f = +-g e_i).
    More orientations may be given (any labels of SIX_POSITIONS, repeated). Derived in notebook 10.
    """
    labels = _check_labels(orientations)
    return calibrate_linear_triad(orientation_reference(labels, positive("g_mps2", g_mps2)), readings_mps2,
                                  sigma=sigma_mps2, name="readings_mps2")


def up_down_formulas(up, down, magnitude: float):
    """The lecture's simple formulas for orthogonal axes: bias = (up + down)/2, scale = (up - down)/(2 g).

    up, down: readings of an axis when the true input is +magnitude and -magnitude (g for an
    accelerometer, the table rate for a gyro). Returns (bias, scale) where scale ~ 1 + s.
    """
    up = np.asarray(up, dtype=float)
    down = np.asarray(down, dtype=float)
    return 0.5 * (up + down), (up - down) / (2.0 * positive("magnitude", magnitude))


def six_position_simple(readings_mps2, orientations=SIX_POSITIONS, *, g_mps2: float = G0_MPS2):
    """bias (3,) and scale (3,) of each accelerometer axis from its own up/down pair only.

    Equal to the LS solution's b and diag(M) when there is no misalignment and no noise; with noise
    the LS bias uses all six readings (variance sigma^2/6 instead of sigma^2/2).
    """
    labels = _check_labels(orientations)
    y = as_array("readings_mps2", readings_mps2)
    if y.ndim == 3:
        y = y.mean(axis=1)
    if y.shape != (len(labels), 3):
        raise ValueError(f"readings_mps2 must have shape ({len(labels)}, 3) or ({len(labels)}, samples, 3), "
                         f"got {np.shape(readings_mps2)}")
    bias, scale = np.zeros(3), np.zeros(3)
    for j, axis in enumerate("xyz"):
        b, s = up_down_formulas(y[labels.index("+" + axis), j], y[labels.index("-" + axis), j], g_mps2)
        bias[j], scale[j] = b, s
    return bias, scale


def turntable_calibration(readings_radps, rates_radps, axes=SIX_POSITIONS, *, sigma_radps=None
                          ) -> SensorCalibration:
    """Gyro calibration on a turntable: the 12 unknowns (M_g, b_g) by least squares.

    The unit is mounted with the axis `axes[i]` ('+z' = body z up) on the table's vertical axis and
    the table turns at rates_radps[i] (> 0 counter-clockwise seen from above, < 0 clockwise); a
    scalar rate means +rate and the same for every position. Use both directions about each axis
    (e.g. axes ('+x','+x','+y','+y','+z','+z') with rates (w,-w,w,-w,w,-w), or SIX_POSITIONS with
    one rate: '-x' up turning counter-clockwise is +x turning clockwise). Earth rate is neglected.
    readings_radps: (n, 3) averaged or (n, k, 3) raw. Derived in notebook 10.
    """
    labels = tuple(axes)
    rates = np.broadcast_to(as_vector("rates_radps", rates_radps), (len(labels),)) \
        if np.ndim(rates_radps) == 0 else as_vector("rates_radps", rates_radps, len(labels))
    ref = orientation_reference(labels, 1.0) * rates[:, None]
    return calibrate_linear_triad(ref, readings_radps, sigma=sigma_radps, name="readings_radps")


def simulate_static_readings(imu: Imu, errors: ImuErrors, f_body_mps2, omega_body_radps, *,
                             n_samples: int, rate_hz: float, rng: np.random.Generator | None):
    """Raw samples of the unit held in n known static conditions (calibration positions).

    f_body_mps2, omega_body_radps: (n, 3) true inputs of each position; returns (f (n, k, 3),
    w (n, k, 3)) with k = n_samples, each position simulated with the measurement model
    (apply_error_model) over k / rate_hz seconds.
    """
    f = as_array("f_body_mps2", f_body_mps2, shape=(None, 3))
    w = as_array("omega_body_radps", omega_body_radps, shape=(f.shape[0], 3))
    k = int(n_samples)
    if k < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples!r}")
    dt = 1.0 / positive("rate_hz", rate_hz)
    fs, ws = np.empty((f.shape[0], k, 3)), np.empty((f.shape[0], k, 3))
    for i in range(f.shape[0]):
        fs[i], ws[i], _, _ = apply_error_model(np.tile(f[i], (k, 1)), np.tile(w[i], (k, 1)), imu, errors, dt, rng)
    return fs, ws


# ---- temperature ---------------------------------------------------------------------------------
@dataclass
class SoakTest:
    """A simulated thermal soak test (heating then cooling) of one accelerometer axis.

    t_s (n,), temp_c (n,) sensor temperature [deg C]; bias_mps2 and scale (n,) measured by flipping
    the axis up/down at each step (up_down_formulas); truth_bias_mps2, truth_scale the true curves.
    """

    t_s: np.ndarray
    temp_c: np.ndarray
    bias_mps2: np.ndarray
    scale: np.ndarray
    truth_bias_mps2: np.ndarray
    truth_scale: np.ndarray
    bias_coeffs: np.ndarray
    scale_coeffs: np.ndarray
    temp_ref_c: float


def simulate_soak_test(rng: np.random.Generator, *, duration_s: float = 7200.0, rate_hz: float = 0.2,
                       temp_min_c: float = -20.0, temp_max_c: float = 60.0, temp_ref_c: float = 20.0,
                       bias_coeffs=(0.02, 4e-4, -6e-6, -1.5e-7), scale_coeffs=(1.001, 2e-5),
                       sigma_mps2: float = 5e-4, g_mps2: float = G0_MPS2) -> SoakTest:
    """Thermal chamber: heat from temp_min_c to temp_max_c (first half), cool back (second half).

    The sensor temperature follows the chamber with a first-order lag (time constant 5 min), so
    heating and cooling sample the curve at different times. True curves, with dT = T - temp_ref_c:
        bias(T)  = sum_k bias_coeffs[k] dT^k   [m/s^2]   (default: cubic)
        scale(T) = sum_k scale_coeffs[k] dT^k            (default: linear)
    Each sample is an up/down flip of the axis averaged so that its noise is sigma_mps2.
    """
    n = int(round(positive("duration_s", duration_s) * positive("rate_hz", rate_hz)))
    if n < 10:
        raise ValueError(f"duration_s * rate_hz gives {n} samples: at least 10 are needed")
    t = np.arange(n) / rate_hz
    half = 0.5 * duration_s
    chamber = np.where(t < half, temp_min_c + (temp_max_c - temp_min_c) * t / half,
                       temp_max_c - (temp_max_c - temp_min_c) * (t - half) / half)
    tau, dt = 300.0, 1.0 / rate_hz
    temp = np.empty(n)
    temp[0] = chamber[0]
    a = dt / (tau + dt)
    for k in range(1, n):
        temp[k] = temp[k - 1] + a * (chamber[k] - temp[k - 1])
    dT = temp - temp_ref_c
    bc = as_vector("bias_coeffs", bias_coeffs)
    sc = as_vector("scale_coeffs", scale_coeffs)
    bias = np.polynomial.polynomial.polyval(dT, bc)
    scale = np.polynomial.polynomial.polyval(dT, sc)
    up = scale * g_mps2 + bias + rng.normal(0, sigma_mps2, n)
    down = -scale * g_mps2 + bias + rng.normal(0, sigma_mps2, n)
    b_meas, s_meas = up_down_formulas(up, down, g_mps2)
    return SoakTest(t_s=t, temp_c=temp, bias_mps2=b_meas, scale=s_meas, truth_bias_mps2=bias,
                    truth_scale=scale, bias_coeffs=bc, scale_coeffs=sc, temp_ref_c=float(temp_ref_c))


@dataclass
class TemperatureFit:
    """A polynomial y(T) = sum_k coeffs[k] ((T - temp_ref_c) / temp_scale_c)^k chosen by the data.

    order: the chosen degree; coeffs (order+1,); Sigma_coeffs their covariance; scores (max_order+1,)
    the criterion of every degree tried (lower is better); rss (max_order+1,) residual sums of squares.
    """

    order: int
    coeffs: np.ndarray
    Sigma_coeffs: np.ndarray
    temp_ref_c: float
    temp_scale_c: float
    scores: np.ndarray
    rss: np.ndarray
    criterion: str

    def __call__(self, temp_c) -> np.ndarray:
        x = (np.asarray(temp_c, dtype=float) - self.temp_ref_c) / self.temp_scale_c
        return np.polynomial.polynomial.polyval(x, self.coeffs)


def fit_temperature_model(temp_c, values, *, max_order: int = 6, criterion: str = "bic") -> TemperatureFit:
    """Fit bias or scale against temperature with the polynomial degree chosen by the data.

    For each degree p = 0..max_order the LS fit (course_lib.lsq.solve on the Vandermonde matrix of
    the normalised temperature) gives the residual sum of squares RSS_p; the chosen degree minimises
        BIC_p = n ln(RSS_p / n) + (p + 1) ln n      (criterion="bic")
        AIC_p = n ln(RSS_p / n) + 2 (p + 1)          (criterion="aic")
    i.e. a higher degree must lower the misfit by more than the price of its extra coefficient.
    """
    T = as_vector("temp_c", temp_c)
    y = as_vector("values", values, T.shape[0])
    if criterion not in ("bic", "aic"):
        raise ValueError(f"criterion must be 'bic' or 'aic', got {criterion!r}")
    max_order = int(max_order)
    n = T.shape[0]
    if max_order < 0 or n < max_order + 2:
        raise ValueError(f"max_order={max_order} needs at least {max_order + 2} samples, got {n}")
    ref = 0.5 * (T.max() + T.min())
    scale = max(0.5 * (T.max() - T.min()), 1e-9)
    x = (T - ref) / scale
    fits, rss = [], np.empty(max_order + 1)
    for p in range(max_order + 1):
        r = lsq.solve(np.vander(x, p + 1, increasing=True), y)
        fits.append(r)
        rss[p] = float(r.residuals @ r.residuals)
    penalty = np.log(n) if criterion == "bic" else 2.0
    scores = n * np.log(np.maximum(rss, 1e-300) / n) + penalty * (np.arange(max_order + 1) + 1)
    p = int(np.argmin(scores))
    s2 = rss[p] / max(n - p - 1, 1)          # residual variance: covariance of the coefficients
    return TemperatureFit(order=p, coeffs=fits[p].x, Sigma_coeffs=fits[p].Sigma_x * s2, temp_ref_c=float(ref),
                          temp_scale_c=float(scale), scores=scores, rss=rss, criterion=criterion)


# ------------------------------------------------------------------------------------------------
# strapdown mechanization
# ------------------------------------------------------------------------------------------------
@dataclass
class NavState:
    """INS state: pos_enu_m (3,), vel_enu_mps (3,), att_rpy_rad (3,), quat (4,) body->local (kept in
    step with att_rpy_rad)."""

    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    att_rpy_rad: np.ndarray
    quat: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        self.pos_enu_m = as_vector("pos_enu_m", self.pos_enu_m, 3).copy()
        self.vel_enu_mps = as_vector("vel_enu_mps", self.vel_enu_mps, 3).copy()
        self.att_rpy_rad = as_vector("att_rpy_rad", self.att_rpy_rad, 3).copy()
        self.quat = quat_from_rpy(self.att_rpy_rad) if self.quat is None else as_vector("quat", self.quat, 4).copy()

    @property
    def R(self) -> np.ndarray:
        return quat_to_R(self.quat)

    def copy(self) -> "NavState":
        return NavState._trusted(self.pos_enu_m.copy(), self.vel_enu_mps.copy(), self.att_rpy_rad.copy(),
                                 self.quat.copy())

    @classmethod
    def _trusted(cls, pos, vel, att, quat) -> "NavState":
        """Build without validation (inside the mechanization loop, where the arrays are known good)."""
        s = object.__new__(cls)
        s.pos_enu_m, s.vel_enu_mps, s.att_rpy_rad, s.quat = pos, vel, att, quat
        return s


def strapdown_step(state: NavState, f_body_mps2, omega_body_radps, dt_s: float, *,
                   g_mps2: float = G0_MPS2, method: str = "quaternion", min_cos_pitch: float = 1e-3) -> NavState:
    """One mechanization step over dt_s with f and w constant over the step (returns a new state).

    attitude  euler:      rpy_mid = rpy + Edot(rpy, w) dt/2,  rpy+ = rpy + Edot(rpy_mid, w) dt
                          (Edot = euler_rates; raises GimbalLockError near pitch +-90 deg, or
                          when the step crosses it)
              quaternion: q+ = q (x) exp(w dt),  q_mid = q (x) exp(w dt/2)
    velocity  v+ = v + (R_mid f + g_n) dt          (gravity removal: g_n = [0, 0, -g])
    position  p+ = p + (v + v+)/2 dt
    Both attitude forms give the same R to O(dt^3) per step away from gimbal lock. Flat Earth,
    no Earth rate (module docstring).
    """
    if method == "quaternion":           # scalar arithmetic: this runs 100 times per second of data
        wx, wy, wz = (float(c) * dt_s for c in omega_body_radps)
        q = tuple(float(c) for c in state.quat)
        q_mid = _qmul(q, _qexp(0.5 * wx, 0.5 * wy, 0.5 * wz))
        qn = _qmul(q, _qexp(wx, wy, wz))
        norm = math.sqrt(qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
        qn = (qn[0] / norm, qn[1] / norm, qn[2] / norm, qn[3] / norm)
        q_new = np.array(qn)
        a_n = _qrot(q_mid, tuple(float(c) for c in f_body_mps2))
        att_new = _rpy_from_quat(qn)
    elif method == "euler":
        w = np.asarray(omega_body_radps, dtype=float)
        att = state.att_rpy_rad
        att_mid = att + 0.5 * dt_s * euler_rates(att, w, min_cos_pitch=min_cos_pitch)
        att_new = att + dt_s * euler_rates(att_mid, w, min_cos_pitch=min_cos_pitch)
        if math.cos(att_new[1]) * math.cos(att[1]) <= 0.0:
            raise GimbalLockError(f"gimbal lock: pitch crosses +-90 deg within the step "
                                  f"({att[1] / DEG:.2f} -> {att_new[1] / DEG:.2f} deg); use method='quaternion'")
        a_n = _qrot(quat_from_rpy(att_mid), tuple(float(c) for c in f_body_mps2))
        q_new = quat_from_rpy(att_new)
    else:
        raise ValueError(f"method must be 'quaternion' or 'euler', got {method!r}")
    v0 = state.vel_enu_mps
    v_new = np.array([v0[0] + a_n[0] * dt_s, v0[1] + a_n[1] * dt_s, v0[2] + (a_n[2] - g_mps2) * dt_s])
    p_new = state.pos_enu_m + 0.5 * (v0 + v_new) * dt_s
    return NavState._trusted(p_new, v_new, att_new, q_new)


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qexp(rx, ry, rz):
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    k = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), k * rx, k * ry, k * rz)


def _qrot(q, v):
    """R(q) v for a unit quaternion, scalar arithmetic: v + 2 w (u x v) + 2 u x (u x v)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


@dataclass
class InsSolution:
    """INS output at the IMU samples: t_s (M,), pos_enu_m, vel_enu_mps, att_rpy_rad (M, 3), quat (M, 4)."""

    t_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    att_rpy_rad: np.ndarray
    quat: np.ndarray


def mechanize(imu_meas: ImuMeasurements, initial: NavState, *, method: str = "quaternion",
              b_accel_mps2=None, b_gyro_radps=None, M_accel=None, M_gyro=None,
              g_mps2: float | None = None, min_cos_pitch: float = 1e-3) -> InsSolution:
    """Pure strapdown INS: integrate an IMU stream from `initial` (the state at imu_meas.t_s[0]).

    Optional corrections (known or calibrated errors) are removed first (correct_imu). Between
    samples k and k+1 the mean of the two samples drives strapdown_step (trapezoidal increments).
    g_mps2 defaults to the gravity the stream was simulated with. Raises GimbalLockError (euler
    method) naming the time at which the pitch reached +-90 deg.
    """
    t = as_vector("imu_meas.t_s", imu_meas.t_s)
    f, w = correct_imu(imu_meas.f_body_mps2, imu_meas.omega_body_radps, b_accel_mps2=b_accel_mps2,
                       b_gyro_radps=b_gyro_radps, M_accel=M_accel, M_gyro=M_gyro)
    g = imu_meas.g_mps2 if g_mps2 is None else float(g_mps2)
    m = t.shape[0]
    pos, vel, att, quat = (np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)))
    s = initial.copy()
    pos[0], vel[0], att[0], quat[0] = s.pos_enu_m, s.vel_enu_mps, s.att_rpy_rad, s.quat
    f_mid = (0.5 * (f[1:] + f[:-1])).tolist()       # Python floats: faster in the scalar step
    w_mid = (0.5 * (w[1:] + w[:-1])).tolist()
    dts = np.diff(t).tolist()
    for k in range(m - 1):
        try:
            s = strapdown_step(s, f_mid[k], w_mid[k], dts[k], g_mps2=g, method=method, min_cos_pitch=min_cos_pitch)
        except GimbalLockError as exc:
            raise GimbalLockError(f"at t = {t[k]:.2f} s: {exc}") from None
        pos[k + 1], vel[k + 1], att[k + 1], quat[k + 1] = s.pos_enu_m, s.vel_enu_mps, s.att_rpy_rad, s.quat
    return InsSolution(t_s=t.copy(), pos_enu_m=pos, vel_enu_mps=vel, att_rpy_rad=att, quat=quat)


def initial_state_from(traj, k: int = 0) -> NavState:
    """The true state of a trajectory at sample k (what an aligned INS starts from)."""
    return NavState(traj.pos_enu_m[k], traj.vel_enu_mps[k], traj.att_rpy_rad[k])


def bias_drift(t_s, *, b_accel_mps2: float = 0.0, b_gyro_radps: float = 0.0, g_mps2: float = G0_MPS2):
    """The lecture's error growth of a static, level INS with a constant bias (horizontal axis).

    accelerometer bias b:   v_err = b t,        p_err = b t^2 / 2
    gyro bias b_w (tilt):   att_err = b_w t,    v_err = g b_w t^2 / 2,   p_err = g b_w t^3 / 6
    Returns (att_err_rad, vel_err_mps, pos_err_m) arrays like t_s (sums of both contributions).
    """
    t = np.asarray(t_s, dtype=float)
    att = b_gyro_radps * t
    vel = b_accel_mps2 * t + g_mps2 * b_gyro_radps * t ** 2 / 2.0
    pos = b_accel_mps2 * t ** 2 / 2.0 + g_mps2 * b_gyro_radps * t ** 3 / 6.0
    return att, vel, pos
