"""The KITTI drive shipped inside the ``gtsam`` wheel: 100 Hz IMU, 1 Hz GPS positions (floor 3, data).

GTSAM's Python wheel carries, in ``gtsam/Data/``, the files its own ``examples/IMUKittiExampleGPS.py``
reads: ``KittiEquivBiasedImu.txt`` (time, dt, specific force [m/s^2] and angular rate [rad/s] in
the IMU frame, x forward, y left, z up: about 470 s at 100 Hz), ``KittiEquivBiasedImu_metadata.txt``
(the body-to-IMU pose and the noise sigmas the example uses) and ``KittiGps_converted.txt`` (GPS
positions [m] in a local level frame, z up, about 1 Hz). They are read from the installed wheel,
never copied, and verified against the SHA-256 of the copies the kit was tested on (gtsam 4.3.0).
Used by benchmarks/gnss_ins.py and tests/test_gnss_ins_graph.py.

Source: A. Geiger, P. Lenz, C. Stiller, R. Urtasun, "Vision meets Robotics: The KITTI Dataset",
IJRR 2013 (CC BY-NC-SA 3.0), as converted by the GTSAM authors (BSD).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fetching import DataIntegrityError, sha256_of
from .paths import DataNotFoundError

__all__ = ["KITTI_FILES", "KittiDrive", "kitti_file", "load_kitti"]

KITTI_FILES = {
    "KittiEquivBiasedImu.txt": ("90264418a69979eccd6d84eb69560225dff544bf6affe353ea37bb70d4ecf38a", 6648928),
    "KittiEquivBiasedImu_metadata.txt": ("70f51ea40a05f1097484634d60064f16bc1622abcaa872458e555442afa44580", 221),
    "KittiGps_converted.txt": ("aa6f2a1332a40e8cbcd071de650f6b62fc58253e8bef83c8efeb51548dc9102c", 42122),
}
"""file name in gtsam/Data -> (SHA-256, size in bytes) of the gtsam 4.3.0 wheel's copy."""

CITATION = ("A. Geiger, P. Lenz, C. Stiller, R. Urtasun, 'Vision meets Robotics: The KITTI Dataset', IJRR 32(11), "
            "2013 (CC BY-NC-SA 3.0); files from the GTSAM wheel (gtsam/Data, BSD), as in its IMUKittiExampleGPS.py")


def kitti_file(name: str) -> Path:
    """Path of one KITTI file inside the installed gtsam wheel, verified against its SHA-256."""
    if name not in KITTI_FILES:
        raise DataNotFoundError(f"{name!r} is not one of the KITTI files of the gtsam wheel: {sorted(KITTI_FILES)}")
    try:
        import gtsam
    except ImportError:
        raise DataNotFoundError("the KITTI drive is read from the gtsam wheel, which is not installed: "
                                "pip install gtsam==4.3.0 (it is in environment-dev.txt)") from None
    path = Path(gtsam.__file__).parent / "Data" / name
    if not path.is_file():
        raise DataNotFoundError(f"{path} is missing: this gtsam wheel does not ship the KITTI example data "
                                "(gtsam 4.3.0 does)")
    sha = KITTI_FILES[name][0]
    got = sha256_of(path)
    if got != sha:
        raise DataIntegrityError(f"{name}: the gtsam wheel's copy {path} has SHA-256 {got}, the kit expects {sha} "
                                 "(another gtsam version? the kit was tested with gtsam 4.3.0)")
    return path


@dataclass(frozen=True)
class KittiDrive:
    """t_imu_s (K,), dt_imu_s (K,) (each sample's own interval), f_body_mps2 (K, 3),
    omega_body_radps (K, 3); t_gps_s (G,), pos_gps_m (G, 3) (local level frame, z up); the metadata's
    sigmas: sigma_accel (m/s^2/sqrt(Hz)), sigma_gyro (rad/s/sqrt(Hz)), sigma_integration,
    sigma_accel_bias, sigma_gyro_bias (per sqrt(s) as GTSAM's example reads them), avg_dt_s."""

    t_imu_s: np.ndarray
    dt_imu_s: np.ndarray
    f_body_mps2: np.ndarray
    omega_body_radps: np.ndarray
    t_gps_s: np.ndarray
    pos_gps_m: np.ndarray
    sigma_accel: float
    sigma_gyro: float
    sigma_integration: float
    sigma_accel_bias: float
    sigma_gyro_bias: float
    avg_dt_s: float


def load_kitti() -> KittiDrive:
    """Read the three files (IMU as the example does: one sample per line after the header)."""
    meta = np.loadtxt(kitti_file("KittiEquivBiasedImu_metadata.txt"), skiprows=1)
    if meta.shape != (12,):
        raise ValueError(f"KITTI metadata: expected 12 numbers, got {meta.shape}")
    if np.any(meta[:6] != 0):
        raise ValueError("KITTI metadata: the kit, like GTSAM's example, supports only an IMU frame equal to the body frame")
    imu = np.loadtxt(kitti_file("KittiEquivBiasedImu.txt"), skiprows=1)
    gps = np.loadtxt(kitti_file("KittiGps_converted.txt"), skiprows=1, delimiter=",")
    return KittiDrive(t_imu_s=imu[:, 0], dt_imu_s=imu[:, 1], f_body_mps2=imu[:, 2:5], omega_body_radps=imu[:, 5:8],
                      t_gps_s=gps[:, 0], pos_gps_m=gps[:, 1:4], sigma_accel=float(meta[6]),
                      sigma_gyro=float(meta[7]), sigma_integration=float(meta[8]), sigma_accel_bias=float(meta[9]),
                      sigma_gyro_bias=float(meta[10]), avg_dt_s=float(meta[11]))
