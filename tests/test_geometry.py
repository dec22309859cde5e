import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ardrone_autoland import geometry as g

angles = st.floats(-3.0, 3.0)
tilts = st.floats(-0.4, 0.4)


def test_level_camera_looks_down_with_image_x_along_world_x() -> None:
    r = g.camera_rotation_world(0.0)
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, -1])
    np.testing.assert_allclose(r @ [1, 0, 0], [1, 0, 0])


def test_nose_points_along_world_y_at_yaw_zero() -> None:
    r = g.body_rotation_world(0.0)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r @ [0, 0, 1], [0, 0, -1], atol=1e-12)


def test_positive_theta_raises_the_nose() -> None:
    nose = g.body_rotation_world(0.0, theta_rad=0.2) @ [1, 0, 0]
    assert nose[2] == pytest.approx(math.sin(0.2))


def test_positive_phi_lowers_the_right_side() -> None:
    right = g.body_rotation_world(0.0, phi_rad=0.2) @ [0, 1, 0]
    assert right[2] == pytest.approx(-math.sin(0.2))


def test_body_rotation_matches_parrot_euler_order() -> None:
    # Body-to-NED is Rz(psi) Ry(theta) Rx(phi); world = ENU-like swap of NED.
    enu_from_ned = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    psi, theta, phi = 0.7, 0.1, -0.15
    expected = enu_from_ned @ g.rot_z(psi) @ g.rot_y(theta) @ g.rot_x(phi)
    np.testing.assert_allclose(
        g.body_rotation_world(g.yaw_from_psi(psi), theta, phi), expected, atol=1e-12
    )


@given(angles, tilts, tilts)
def test_camera_angles_round_trip(yaw: float, roll: float, pitch: float) -> None:
    got = g.camera_angles_from_rotation(g.camera_rotation_world(yaw, roll, pitch))
    assert got == pytest.approx((yaw, roll, pitch), abs=1e-9)


@given(angles, st.floats(-5, 5), st.floats(-5, 5))
def test_heading_round_trip(yaw: float, dx: float, dy: float) -> None:
    f, r = g.world_to_heading(dx, dy, yaw)
    assert g.heading_to_world(f, r, yaw) == pytest.approx((dx, dy), abs=1e-9)


@given(angles, st.floats(-5, 5), st.floats(-5, 5))
def test_heading_frame_agrees_with_body_rotation(yaw: float, vf: float, vr: float) -> None:
    v = g.body_velocity_to_world(vf, vr, 0.0, yaw)
    assert (v[0], v[1]) == pytest.approx(g.heading_to_world(vf, vr, yaw), abs=1e-9)


def test_wrap_angle() -> None:
    assert g.wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert g.wrap_angle(-0.1) == pytest.approx(-0.1)
