"""Frames, rotations and the one documented mapping between navdata angles and camera pose.

Frames (see docs/conventions.md):

* **world** = the marker frame, as in the paper: origin at the marker centre, x and y in the
  marker plane along OpenCV's ArUco marker axes (x to the right of the printed marker, y
  towards its top), z out of the marker face, so a camera's z is its height above the
  marker.
* **body** = Parrot's body frame: x forward, y right, z down.
* **cam** = OpenCV's camera frame for the bottom camera: x to the image right, y to the
  image bottom, z along the optical axis. The AR.Drone 2.0 bottom camera looks straight
  down with the top of its image towards the drone's nose, so x_cam = y_body,
  y_cam = -x_body, z_cam = z_body.

Attitude:

* Navdata reports Parrot's Euler angles: ``theta`` (pitch, positive nose up), ``phi``
  (roll, positive right side down) and ``psi`` (heading, positive clockwise seen from
  above), body-to-NED as ``Rz(psi) Ry(theta) Rx(phi)``.
* The camera-to-world rotation is ``Rz(yaw) @ diag(1, -1, -1) @ Rx(pitch) @ Ry(roll)``:
  the camera looks straight down at roll = pitch = 0 and its image x axis lies along the
  marker's x axis at yaw = 0. With the mounting above this gives exactly
  ``roll = -phi``, ``pitch = theta`` and ``yaw = -psi + offset`` (derivation in
  docs/conventions.md); :func:`camera_tilt_from_navdata` is the only place that says so.
* The drone's world yaw is the camera yaw: positive counter-clockwise about the world z
  axis. At yaw 0 the nose points along world +y and the right side along world +x.

PCMD signs (Parrot SDK): roll > 0 tilts right and moves along body +y; pitch > 0 raises the
nose and moves backwards (so forward flight is pitch < 0); gaz > 0 climbs; yaw > 0 turns
clockwise seen from above, which *decreases* world yaw.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Rotation by pi about x: camera looking straight down with image x along world x.
DOWN = np.diag([1.0, -1.0, -1.0])

# Columns: the camera axes expressed in the body frame (x_cam = y_body, y_cam = -x_body).
CAM_TO_BODY = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def rot_x(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(angle_rad: float) -> float:
    """The same angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def camera_rotation_world(
    yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0
) -> FloatArray:
    """Camera-to-world (marker) rotation ``Rz(yaw) @ diag(1,-1,-1) @ Rx(pitch) @ Ry(roll)``."""
    return rot_z(yaw_rad) @ DOWN @ rot_x(pitch_rad) @ rot_y(roll_rad)


def camera_angles_from_rotation(r_world_cam: FloatArray) -> tuple[float, float, float]:
    """Inverse of :func:`camera_rotation_world`: ``(yaw_rad, roll_rad, pitch_rad)``."""
    r = np.asarray(r_world_cam, dtype=np.float64)
    # With A = Rx(pitch) Ry(roll), R = Rz(yaw) D A and the third row of Rz(yaw) D is
    # (0, 0, -1), so R[2] = -A[2] = -(-cos p sin r, sin p, cos p cos r): no yaw in it.
    a2 = -r[2]
    pitch = math.asin(max(-1.0, min(1.0, float(a2[1]))))
    roll = math.atan2(float(-a2[0]), float(a2[2]))
    a = rot_x(pitch) @ rot_y(roll)
    m = r @ a.T @ DOWN.T  # = Rz(yaw)
    yaw = math.atan2(float(m[1, 0]), float(m[0, 0]))
    return yaw, roll, pitch


def camera_tilt_from_navdata(theta_rad: float, phi_rad: float) -> tuple[float, float]:
    """Camera ``(roll_rad, pitch_rad)`` for the bottom camera from navdata theta and phi."""
    return -phi_rad, theta_rad


def yaw_from_psi(psi_rad: float, offset_rad: float = 0.0) -> float:
    """World yaw from the navdata heading psi; ``offset_rad`` aligns the compass to the marker."""
    return wrap_angle(-psi_rad + offset_rad)


def body_rotation_world(yaw_rad: float, theta_rad: float = 0.0, phi_rad: float = 0.0) -> FloatArray:
    """Body-to-world rotation for world yaw and Parrot pitch/roll (the paper's eq. 10)."""
    roll, pitch = camera_tilt_from_navdata(theta_rad, phi_rad)
    rotation: FloatArray = camera_rotation_world(yaw_rad, roll, pitch) @ CAM_TO_BODY.T
    return rotation


def body_velocity_to_world(
    vx_body_m_s: float,
    vy_body_m_s: float,
    vz_body_m_s: float,
    yaw_rad: float,
    theta_rad: float = 0.0,
    phi_rad: float = 0.0,
) -> FloatArray:
    """Rotate a body-frame velocity (x forward, y right, z down) into the world frame."""
    v = np.array([vx_body_m_s, vy_body_m_s, vz_body_m_s], dtype=np.float64)
    return body_rotation_world(yaw_rad, theta_rad, phi_rad) @ v


def world_to_heading(dx_world_m: float, dy_world_m: float, yaw_rad: float) -> tuple[float, float]:
    """A horizontal world vector in the drone's level heading frame: ``(forward, right)``.

    The controller uses this to turn a position error into PCMD pitch and roll.
    """
    # Heading-frame axes in world: forward = Rz(yaw) (0, 1), right = Rz(yaw) (1, 0).
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    forward = -s * dx_world_m + c * dy_world_m
    right = c * dx_world_m + s * dy_world_m
    return forward, right


def heading_to_world(forward_m: float, right_m: float, yaw_rad: float) -> tuple[float, float]:
    """Inverse of :func:`world_to_heading`: ``(dx_world, dy_world)``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * right_m - s * forward_m, s * right_m + c * forward_m
