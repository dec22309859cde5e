"""The paper's Kalman filter against steps computed by hand, and eq. 10's rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ardrone_autoland.estimation import (
    KalmanParams,
    KalmanState,
    NavReading,
    fuse_altitude,
    heading_map,
    predict,
    transition,
    update_navdata,
    update_vision,
    world_velocity,
)
from ardrone_autoland.geometry import heading_to_world

P = KalmanParams()


def test_defaults_are_the_papers() -> None:
    assert P.process_noise == (0.1, 0.1, 0.1, 0.3, 0.3, 0.3)
    assert P.navdata_noise == (0.1, 0.1, 0.05, 0.05)


def test_transition_is_eq4() -> None:
    f = transition(0.04)
    expected = np.eye(6)
    for i in range(3):
        expected[i, i + 3] = 0.04
    assert np.array_equal(f, expected)


def test_predict_by_hand() -> None:
    s = KalmanState(np.array([1.0, 2.0, 1.0, 0.5, -0.25, 0.0]), np.eye(6))
    out = predict(s, 0.1, P)
    assert np.allclose(out.x, [1.05, 1.975, 1.0, 0.5, -0.25, 0.0])
    # P' = F P F^T + Q with P = I: position block 1 + dt^2 + 0.1, cross terms dt.
    assert out.p[0, 0] == pytest.approx(1.0 + 0.01 + 0.1)
    assert out.p[3, 3] == pytest.approx(1.0 + 0.3)
    assert out.p[0, 3] == pytest.approx(0.1)
    assert out.p[0, 1] == pytest.approx(0.0)


def test_process_noise_per_second_scales_with_dt() -> None:
    s = KalmanState(np.zeros(6), np.zeros((6, 6)))
    out = predict(s, 0.5, KalmanParams(process_noise_per_s=True))
    assert out.p[0, 0] == pytest.approx(0.05)
    assert out.p[5, 5] == pytest.approx(0.15)


def test_navdata_update_by_hand() -> None:
    # Diagonal P: each measured component is a scalar update k = p / (p + r).
    s = KalmanState(
        np.array([0.3, 0.4, 1.0, 0.0, 0.0, 0.0]), np.diag([1.0, 1.0, 0.3, 0.2, 0.2, 0.2])
    )
    out = update_navdata(s, 1.2, (0.1, -0.2, 0.05), P)
    kz = 0.3 / (0.3 + 0.1)
    kvx = 0.2 / (0.2 + 0.1)
    kvy = 0.2 / (0.2 + 0.05)
    assert out.x[2] == pytest.approx(1.0 + kz * 0.2)
    assert out.x[3] == pytest.approx(kvx * 0.1)
    assert out.x[4] == pytest.approx(kvy * -0.2)
    assert out.x[5] == pytest.approx(kvy * 0.05)
    # x, y are not measured by navdata (H = [0 I4]) and P is diagonal: untouched.
    assert out.x[0] == pytest.approx(0.3) and out.x[1] == pytest.approx(0.4)
    assert out.p[2, 2] == pytest.approx((1 - kz) * 0.3)
    assert out.p[0, 0] == pytest.approx(1.0)


def test_vision_update_removes_drift() -> None:
    s = KalmanState(
        np.array([0.3, -0.1, 1.0, 0.0, 0.0, 0.0]), np.diag([0.5, 0.5, 0.5, 0.1, 0.1, 0.1])
    )
    out = update_vision(s, (0.0, 0.0, 1.0), P)
    k = 0.5 / (0.5 + P.vision_noise[0])
    assert out.x[0] == pytest.approx(0.3 * (1 - k))
    assert abs(out.x[0]) < 0.001


def test_correlated_update_moves_velocity() -> None:
    # After a predict, position and velocity are correlated: a position fix corrects both.
    s = predict(KalmanState(np.array([0.0, 0, 1, 0.2, 0, 0]), np.eye(6) * 0.1), 0.5, P)
    out = update_vision(s, (0.0, 0.0, 1.0), P)
    assert out.x[3] < 0.2


def test_covariance_stays_symmetric_positive() -> None:
    s = KalmanState.create((0.0, 0.0, 1.0))
    for i in range(200):
        s = predict(s, 0.005, P)
        s = update_navdata(s, 1.0, (0.0, 0.01, 0.0), P)
        if i % 7 == 0:
            s = update_vision(s, (0.0, 0.0, 1.0), P)
    assert np.allclose(s.p, s.p.T)
    assert np.all(np.linalg.eigvalsh(s.p) > 0)


def test_states_are_frozen() -> None:
    s = KalmanState.create((0.0, 0.0, 1.0))
    with pytest.raises(ValueError):
        s.x[0] = 1.0


def test_fuse_altitude_eq27() -> None:
    assert fuse_altitude(1.0, 2.0) == pytest.approx(0.7 * 1.0 + 0.3 * 2.0)
    assert fuse_altitude(1.0, 2.0, sonar_weight=1.0) == pytest.approx(1.0)


def _reading(
    vx: float, vy: float, vz: float, theta: float = 0.0, phi: float = 0.0, psi: float = 0.0
) -> NavReading:
    return NavReading(0.0, 1.0, vx, vy, vz, theta, phi, psi)


@pytest.mark.parametrize(
    ("psi", "offset", "body", "world"),
    [
        # yaw 0: nose along world +y, right along +x, body z down = world -z.
        (0.0, 0.0, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        (0.0, 0.0, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
        (0.0, 0.0, (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),
        # psi = +90 deg (clockwise) -> world yaw -90 deg: nose along world +x.
        (math.pi / 2, 0.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
        (math.pi / 2, 0.0, (0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),
        # the offset adds world yaw: psi 0 with offset +90 deg -> nose along world -x.
        (0.0, math.pi / 2, (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
        (math.pi, 0.0, (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)),
    ],
)
def test_velocity_rotation_known_angles(
    psi: float, offset: float, body: tuple[float, float, float], world: tuple[float, float, float]
) -> None:
    v = world_velocity(_reading(*body, psi=psi), offset)
    assert np.allclose(v, world, atol=1e-12)


def test_velocity_rotation_with_pitch() -> None:
    # Nose up by theta: the forward body axis points up in the world.
    theta = 0.2
    v = world_velocity(_reading(1.0, 0.0, 0.0, theta=theta), 0.0)
    assert np.allclose(v, (0.0, math.cos(theta), math.sin(theta)), atol=1e-12)
    # Right side down by phi: the right body axis points down.
    phi = 0.1
    v = world_velocity(_reading(0.0, 1.0, 0.0, phi=phi), 0.0)
    assert np.allclose(v, (math.cos(phi), 0.0, -math.sin(phi)), atol=1e-12)
    assert np.linalg.norm(
        world_velocity(_reading(0.3, -0.4, 0.1, 0.1, -0.2, 1.0), 0.3)
    ) == pytest.approx(math.sqrt(0.09 + 0.16 + 0.01))


def test_heading_map_is_heading_to_world() -> None:
    for yaw in (0.0, 0.7, -2.0):
        m = heading_map(yaw)
        assert m @ np.array([0.3, -0.1]) == pytest.approx(heading_to_world(0.3, -0.1, yaw))


def test_bias_states_enter_the_flow_and_the_model() -> None:
    s = KalmanState.create((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), P, bias_states=True)
    assert s.x.shape == (10,) and s.p.shape == (10, 10) and s.has_biases
    assert np.diag(s.p)[6:] == pytest.approx([P.flow_bias_var] * 2 + [P.accel_bias_var] * 2)
    # The acceleration bias drives the velocity and the position through accel_map.
    f = transition(0.1, 0.5, 10, heading_map(0.0))
    assert f[3:5, 8:10] == pytest.approx(0.1 * heading_map(0.0))
    assert f[0:2, 8:10] == pytest.approx(0.005 * heading_map(0.0))
    biased = KalmanState(np.array([0, 0, 1, 0, 0, 0, 0.0, 0.0, 0.2, 0.0]), s.p)
    out = predict(biased, 0.1, P, accel_m_s2=(0.0, 0.0), drag_per_s=0.5, accel_map=heading_map(0.0))
    assert out.x[4] == pytest.approx(0.02)  # forward at yaw 0 is world +y
    assert out.x[8] == pytest.approx(0.2)  # a random walk: the mean stays
    # A velocity reading of v + M b: the flow's bias takes part of a reading's surprise.
    read = update_navdata(s, 1.0, (0.0, 0.05, 0.0), P, heading_map(0.0))
    assert read.x[6] > 0.0 and read.x[4] > 0.0
    assert read.x[6] + read.x[4] < 0.05


def test_a_consider_update_leaves_the_biases() -> None:
    s = KalmanState.create((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), P, bias_states=True)
    s = predict(s, 1.0, P, accel_m_s2=(0.0, 0.0), drag_per_s=0.5, accel_map=heading_map(0.0))
    learned = update_vision(s, (0.0, 0.3, 1.0), P)
    kept = update_vision(s, (0.0, 0.3, 1.0), P, learn_biases=False)
    assert learned.x[8:] != pytest.approx(s.x[8:])  # the bias took part of the jump
    assert np.array_equal(kept.x[6:], s.x[6:])
    assert np.array_equal(kept.p[6:, 6:], s.p[6:, 6:])
    assert kept.x[1] == pytest.approx(learned.x[1], abs=0.05)
    assert np.all(np.linalg.eigvalsh(kept.p) > 0.0)


def test_position_and_velocity_are_three_states_with_the_biases() -> None:
    s = KalmanState.create((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), P, bias_states=True)
    assert s.position_m.tolist() == [1.0, 2.0, 3.0]
    assert s.velocity_m_s.tolist() == [0.1, 0.2, 0.3]
    assert s.flow_bias_m_s == (0.0, 0.0) and s.accel_bias_m_s2 == (0.0, 0.0)
