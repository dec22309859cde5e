"""Marker poses checked against a ChArUco board photo (a ground truth nobody has to trust).

A ChArUco board's chessboard corners are saddle points found independently of the marker
corners; ``solvePnP`` on them gives the board's pose to ~0.1-0.2 px. Each marker's pose,
estimated alone from its own four corners, is then compared with where the board says the
marker is: the error of its centre, of its normal (a flipped planar pose is 20-45 degrees
off), and of the camera position in the marker frame. ``benchmarks/bench_vision.py
--real-aruco`` and the tests run it on OpenCV's tutorial photos (``real-aruco/``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.geometry import camera_angles_from_rotation
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import MarkerObservation
from ardrone_autoland.vision.pose import marker_object_points

FloatArray = NDArray[np.float64]

# A normal this far from the board's is a flipped pose, not noise: flips measured 22-45
# degrees, noise 0.4-3 (and 9 for one 20 px marker).
FLIP_DEG = 15.0


@dataclass(frozen=True, slots=True, eq=False)
class BoardPose:
    """The board's pose in the camera frame, from its chessboard corners."""

    r_cam_board: FloatArray
    t_cam_board_m: FloatArray
    reprojection_error_px: float
    corners: int


@dataclass(frozen=True, slots=True)
class MarkerCheck:
    """One marker's pose against the board's."""

    marker_id: int
    size_px: float
    centre_error_m: float  # marker centre in the camera frame
    normal_error_deg: float
    camera_position_error_m: float  # camera centre in the marker frame
    ambiguous: bool
    alternative_normal_error_deg: float  # nan without an alternative

    @property
    def flipped(self) -> bool:
        return self.normal_error_deg > FLIP_DEG

    @property
    def right_or_reported(self) -> bool:
        """The right solution, or an ambiguity reported with the right one as alternative."""
        return not self.flipped or (self.ambiguous and self.alternative_normal_error_deg < FLIP_DEG)


def charuco_board_pose(
    gray: NDArray[np.uint8], camera: CameraModel, board: cv2.aruco.CharucoBoard
) -> BoardPose | None:
    """The board pose from the chessboard corners alone (``None`` with fewer than 6)."""
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < 6:
        return None
    # The stubs want a sequence of corner arrays; ChArUco corners are one Nx1x2 array.
    obj, img = board.matchImagePoints(corners, ids)  # type: ignore[call-overload]
    obj = np.asarray(obj, np.float64).reshape(-1, 3)
    img = np.asarray(img, np.float64).reshape(-1, 2)
    ok, rvec, tvec = cv2.solvePnP(obj, img, camera.matrix, camera.dist_coeffs)
    if not ok:
        return None
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.matrix, camera.dist_coeffs)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    r, _ = cv2.Rodrigues(rvec)
    return BoardPose(
        np.asarray(r, np.float64), np.asarray(tvec, np.float64).reshape(3), err, len(obj)
    )


def marker_pose_from_board(
    board: cv2.aruco.CharucoBoard, pose: BoardPose, marker_id: int, size_m: float
) -> tuple[FloatArray, FloatArray]:
    """``(r_world_cam, camera centre)`` of one marker of the board, in this package's marker
    frame (``geometry``: x right, y up the printed marker, z out of its face)."""
    ids = [int(i) for i in np.asarray(board.getIds()).ravel()]
    corners_board = np.asarray(board.getObjPoints()[ids.index(marker_id)], np.float64).reshape(4, 3)
    cam = corners_board @ pose.r_cam_board.T + pose.t_cam_board_m
    # The rigid motion taking our marker corners (same OpenCV order) to them (Kabsch).
    ours = marker_object_points(size_m)
    pc, qc = ours.mean(axis=0), cam.mean(axis=0)
    u, _, vt = np.linalg.svd((ours - pc).T @ (cam - qc))
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(vt.T @ u.T)))])
    r_cam_marker = vt.T @ d @ u.T
    t = qc - r_cam_marker @ pc
    return r_cam_marker.T, -r_cam_marker.T @ t


def marker_attitude_rad(r_world_cam: FloatArray) -> tuple[float, float]:
    """``(roll, pitch)`` of the camera over a marker: what an IMU would give over a level one."""
    _, roll, pitch = camera_angles_from_rotation(r_world_cam)
    return roll, pitch


def _normal_cam(r_world_cam: FloatArray) -> FloatArray:
    return np.asarray(r_world_cam, np.float64)[2, :]  # the marker's z axis, in the camera frame


def _angle_deg(u: FloatArray, v: FloatArray) -> float:
    cos = float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def check_markers(
    observations: Sequence[MarkerObservation],
    board: cv2.aruco.CharucoBoard,
    pose: BoardPose,
    size_m: float,
) -> list[MarkerCheck]:
    """Each observation of a board marker against the board pose, by id."""
    out = []
    for o in sorted(observations, key=lambda o: o.marker_id):
        r_true, c_true = marker_pose_from_board(board, pose, o.marker_id, size_m)
        r = np.asarray(o.r_world_cam)
        c = np.asarray(o.camera_position_m)
        centre = -r.T @ c
        centre_true = -r_true.T @ c_true
        alt = math.nan
        if o.ambiguous and o.alternative_r_world_cam is not None:
            alt = _angle_deg(_normal_cam(o.alternative_r_world_cam), _normal_cam(r_true))
        out.append(
            MarkerCheck(
                marker_id=o.marker_id,
                size_px=o.size_px,
                centre_error_m=float(np.linalg.norm(centre - centre_true)),
                normal_error_deg=_angle_deg(_normal_cam(r), _normal_cam(r_true)),
                camera_position_error_m=float(np.linalg.norm(c - c_true)),
                ambiguous=o.ambiguous,
                alternative_normal_error_deg=alt,
            )
        )
    return out
