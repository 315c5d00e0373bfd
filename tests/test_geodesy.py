"""course_lib.geodesy against certified reference points and round-trip identities (hypothesis)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from course_lib import geodesy

lat = st.floats(-89.999, 89.999)
lon = st.floats(-180.0, 180.0)
height = st.floats(-1_000.0, 40_000_000.0)  # from below sea level to beyond GEO altitude


def test_epsg_guidance_note_7_2_example():
    # IOGP/EPSG Guidance Note 7-2, geographic 3D <-> geocentric example on WGS 84:
    # 53 deg 48' 33.820" N, 2 deg 07' 46.380" E, h = 73.0 m -> X, Y, Z given to the millimetre.
    lla = [53 + 48 / 60 + 33.820 / 3600, 2 + 7 / 60 + 46.380 / 3600, 73.0]
    xyz = geodesy.lla_to_ecef(lla)
    np.testing.assert_allclose(xyz, [3771793.968, 140253.342, 5124304.349], atol=1e-3)
    back = geodesy.ecef_to_lla([3771793.968, 140253.342, 5124304.349])
    np.testing.assert_allclose(back[:2], lla[:2], atol=1e-8)  # 1e-8 deg ~ 1 mm
    assert back[2] == pytest.approx(73.0, abs=1e-3)


def test_axes_and_poles():
    np.testing.assert_allclose(geodesy.lla_to_ecef([0, 0, 0]), [geodesy.WGS84_A_M, 0, 0], atol=1e-9)
    np.testing.assert_allclose(geodesy.lla_to_ecef([0, 90, 100]), [0, geodesy.WGS84_A_M + 100, 0], atol=1e-8)
    np.testing.assert_allclose(geodesy.lla_to_ecef([90, 0, 0]), [0, 0, geodesy.WGS84_B_M], atol=1e-8)
    np.testing.assert_allclose(geodesy.ecef_to_lla([0, 0, -geodesy.WGS84_B_M - 5]), [-90, 0, 5], atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(lat, lon, height)
def test_lla_ecef_lla_round_trip(phi, lam, h):
    back = geodesy.ecef_to_lla(geodesy.lla_to_ecef([phi, lam, h]))
    # 1e-9 deg is 0.1 mm on the ground; longitude wraps at +-180
    assert abs(back[0] - phi) < 1e-9
    assert abs((back[1] - lam + 180.0) % 360.0 - 180.0) < 1e-9
    assert abs(back[2] - h) < 1e-6 * max(1.0, abs(h) / 1e6)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(6.0e6, 4.3e7))
def test_ecef_lla_ecef_round_trip(a, b, c, radius):
    v = np.array([a, b, c])
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0])
    p = radius * v / np.linalg.norm(v)
    np.testing.assert_allclose(geodesy.lla_to_ecef(geodesy.ecef_to_lla(p)), p, atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(lat, lon)
def test_rotation_is_proper_and_up_is_the_ellipsoid_normal(phi, lam):
    R = geodesy.rot_enu_ecef(phi, lam)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    # Up is the direction in which h grows: the difference of two points on the same normal
    d = geodesy.lla_to_ecef([phi, lam, 1000.0]) - geodesy.lla_to_ecef([phi, lam, 0.0])
    np.testing.assert_allclose(R @ d, [0, 0, 1000.0], atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(lat, lon, st.floats(-5e4, 5e4), st.floats(-5e4, 5e4), st.floats(-5e3, 5e3))
def test_enu_round_trip(phi, lam, e, n, u):
    origin = (phi, lam, 50.0)
    p = geodesy.enu_to_ecef([e, n, u], origin)
    np.testing.assert_allclose(geodesy.ecef_to_enu(p, origin), [e, n, u], atol=1e-6)
    v = geodesy.enu_to_ecef_vector([e, n, u], origin)
    np.testing.assert_allclose(geodesy.ecef_to_enu_vector(v, origin), [e, n, u], atol=1e-9)
    assert np.linalg.norm(v) == pytest.approx(np.linalg.norm([e, n, u]), rel=1e-12)


def test_enu_of_a_small_northward_step_matches_the_meridian_arc():
    # moving 1e-5 deg north changes n by M dphi, M = a (1 - e^2) / (1 - e^2 sin^2 phi)^1.5
    phi = 22.3
    origin = (phi, 114.2, 0.0)
    p = geodesy.lla_to_ecef([phi + 1e-5, 114.2, 0.0])
    s2 = np.sin(np.radians(phi)) ** 2
    M = geodesy.WGS84_A_M * (1 - geodesy.WGS84_E2) / (1 - geodesy.WGS84_E2 * s2) ** 1.5
    enu = geodesy.ecef_to_enu(p, origin)
    assert enu[1] == pytest.approx(M * np.radians(1e-5), rel=1e-6)
    assert abs(enu[0]) < 1e-9


def test_elevation_azimuth_of_known_directions():
    origin = (22.3, 114.2, 10.0)
    rx = geodesy.lla_to_ecef(origin)
    targets_enu = np.array([[0, 0, 2e7], [1e6, 0, 0], [0, 1e6, 1e6], [-1e6, -1e6, 0]])
    el, az = geodesy.elevation_azimuth(rx, geodesy.enu_to_ecef(targets_enu, origin))
    np.testing.assert_allclose(el, [90, 0, 45, 0], atol=1e-9)
    wrapped = (az[1:] - [90, 0, 225] + 180.0) % 360.0 - 180.0  # 359.999... deg is north too
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


def test_elevation_azimuth_per_row_receivers():
    # (K, 3) receivers: each row in its own local frame, same as calling it row by row
    rng = np.random.default_rng(1)
    rx = geodesy.lla_to_ecef(np.c_[rng.uniform(-60, 60, 5), rng.uniform(-180, 180, 5), np.zeros(5)])
    sv = rng.normal(size=(5, 3)) * 2e7
    el, az = geodesy.elevation_azimuth(rx, sv)
    for i in range(5):
        e1, a1 = geodesy.elevation_azimuth(rx[i], sv[i:i + 1])
        assert el[i] == pytest.approx(e1[0], abs=1e-12) and az[i] == pytest.approx(a1[0], abs=1e-12)


@pytest.mark.parametrize("call, match", [
    (lambda: geodesy.lla_to_ecef([95.0, 0.0, 0.0]), "latitude must lie in"),
    (lambda: geodesy.lla_to_ecef([1.0, 2.0]), "last axis of length 3"),
    (lambda: geodesy.ecef_to_lla([0.0, 0.0, 0.0]), "Earth's centre"),
    (lambda: geodesy.ecef_to_lla([np.nan, 0.0, 0.0]), "NaN"),
    (lambda: geodesy.ecef_to_enu([1e6, 0, 0], [[0, 0, 0], [1, 1, 1]]), "one point"),
    (lambda: geodesy.elevation_azimuth([1e6, 0, 0], [[1.0, 2.0]]), "pos_sv_ecef_m"),
])
def test_bad_input_names_the_quantity(call, match):
    with pytest.raises(ValueError, match=match):
        call()
