"""Camera pose in the marker frame from the image of planar points (marker corners).

Three solvers, all returning the camera-to-world rotation and the camera centre in the
marker (world) frame (:mod:`ardrone_autoland.geometry` defines the frames and angles):

* :func:`solve_ippe_square`: OpenCV's ``SOLVEPNP_IPPE_SQUARE`` through ``solvePnPGeneric``,
  which returns *both* poses of the planar ambiguity; :func:`choose_pose` picks one.
* :func:`solve_epnp`: the paper's EPnP, kept for comparison. With four coplanar points
  OpenCV's EPnP is badly conditioned (errors of metres at some poses).
* :func:`solve_with_attitude`: roll and pitch fixed to the IMU's; position and yaw solved
  in closed form (a 2-D similarity between the tilt-compensated ground-plane bearings and
  the known points), then refined by Gauss-Newton on the image residuals.

The paper's eq. 17 (camera position) and eq. 18 (angles) correspond to
``position_m = -R^T t`` and :func:`~ardrone_autoland.geometry.camera_angles_from_rotation`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ardrone_autoland.geometry import camera_angles_from_rotation, camera_rotation_world
from ardrone_autoland.vision.camera import CameraModel

FloatArray = NDArray[np.float64]

# OpenCV's ArUco corner order (top-left, top-right, bottom-right, bottom-left of the
# printed marker) in marker coordinates with x right and y up, for a unit square. This is
# the order SOLVEPNP_IPPE_SQUARE requires.
UNIT_SQUARE = np.array(
    [[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, -0.5, 0.0]], dtype=np.float64
)


def marker_object_points(
    size_m: float, center_xy_m: tuple[float, float] = (0.0, 0.0)
) -> FloatArray:
    """The four corners of a square marker (4x3, OpenCV order) in the marker/pad frame."""
    pts = UNIT_SQUARE * size_m
    pts[:, 0] += center_xy_m[0]
    pts[:, 1] += center_xy_m[1]
    return pts


@dataclass(frozen=True, slots=True, eq=False)
class CameraPose:
    """A camera pose in the marker frame: ``r_world_cam`` (3x3) and the camera centre."""

    r_world_cam: FloatArray
    position_m: FloatArray
    reprojection_error_px: float

    @property
    def angles_rad(self) -> tuple[float, float, float]:
        """``(yaw, roll, pitch)`` in the convention of :mod:`ardrone_autoland.geometry`."""
        return camera_angles_from_rotation(self.r_world_cam)

    @property
    def optical_axis_world(self) -> FloatArray:
        return self.r_world_cam[:, 2]


def pose_from_rvec_tvec(rvec: ArrayLike, tvec: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """OpenCV's marker-to-camera ``(rvec, tvec)`` -> ``(r_world_cam, camera centre)``."""
    r_cw, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    r_cam_world = np.asarray(r_cw, dtype=np.float64)
    t = np.asarray(tvec, dtype=np.float64).reshape(3)
    return r_cam_world.T, -r_cam_world.T @ t


def rvec_tvec_from_pose(
    r_world_cam: FloatArray, position_m: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Inverse of :func:`pose_from_rvec_tvec`."""
    r_cam_world = np.asarray(r_world_cam, dtype=np.float64).T
    rvec, _ = cv2.Rodrigues(r_cam_world)
    tvec = -r_cam_world @ np.asarray(position_m, dtype=np.float64).reshape(3)
    return np.asarray(rvec, dtype=np.float64).reshape(3), tvec


def project_points(
    object_points: FloatArray, camera: CameraModel, r_world_cam: FloatArray, position_m: FloatArray
) -> FloatArray:
    """Image points (Nx2, with the camera's distortion) of world points."""
    rvec, tvec = rvec_tvec_from_pose(r_world_cam, position_m)
    pts, _ = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64).reshape(-1, 1, 3),
        rvec,
        tvec,
        camera.matrix,
        camera.dist_coeffs,
    )
    return np.asarray(pts.reshape(-1, 2), dtype=np.float64)


def reprojection_error_px(
    object_points: FloatArray,
    image_points: FloatArray,
    camera: CameraModel,
    r_world_cam: FloatArray,
    position_m: FloatArray,
) -> float:
    """RMS distance in pixels between ``image_points`` and the projected object points."""
    proj = project_points(object_points, camera, r_world_cam, position_m)
    diff = proj - np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(diff * diff, axis=1))))


def _valid(r: FloatArray, c: FloatArray) -> bool:
    # The camera must be above the marker plane and the numbers finite.
    return bool(np.all(np.isfinite(r)) and np.all(np.isfinite(c)) and c[2] > 0.0)


def solve_ippe_square(
    corners_px: FloatArray, camera: CameraModel, size_m: float, *, refine: bool = True
) -> list[CameraPose]:
    """Both IPPE_SQUARE solutions (best reprojection error first), invalid ones dropped.

    IPPE is closed-form and not a least-squares fit: with 0.05 px of corner noise on a
    head-on marker it returns two poses tilted by about +-1.4 degrees whose reprojection
    errors are ten times the noise. ``refine`` runs Levenberg-Marquardt from each, which
    usually brings both to the level pose; they stay distinct when the ambiguity is real.
    """
    return _solve_generic(
        UNIT_SQUARE * size_m, corners_px, camera, cv2.SOLVEPNP_IPPE_SQUARE, refine
    )


def solve_planar(
    object_points: FloatArray, image_points: FloatArray, camera: CameraModel
) -> list[CameraPose]:
    """Both IPPE solutions for any set of >= 4 coplanar points (z = 0), e.g. a marker pad."""
    return _solve_generic(object_points, image_points, camera, cv2.SOLVEPNP_IPPE, True)


def _solve_generic(
    object_points: FloatArray,
    image_points: FloatArray,
    camera: CameraModel,
    flag: int,
    refine: bool,
) -> list[CameraPose]:
    # Kept in OpenCV's (rvec, tvec) until the end: each conversion is a Python round trip.
    obj = np.ascontiguousarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(image_points, dtype=np.float64).reshape(-1, 1, 2)
    k, dist = camera.matrix, camera.dist_coeffs
    n, rvecs, tvecs, _errs = cv2.solvePnPGeneric(obj, img, k, dist, flags=flag)
    poses: list[CameraPose] = []
    for i in range(int(n)):
        rvec, tvec = rvecs[i], tvecs[i]
        if refine:
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, dist, rvec.copy(), tvec.copy())
        r, c = pose_from_rvec_tvec(rvec, tvec)
        if not _valid(r, c) and refine:
            # LM left the valid side: keep the closed-form pose, as refine_pose does.
            rvec, tvec = rvecs[i], tvecs[i]
            r, c = pose_from_rvec_tvec(rvec, tvec)
        if _valid(r, c):
            proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
            diff = proj.reshape(-1, 2) - img.reshape(-1, 2)
            err = float(np.sqrt(np.mean(np.sum(diff * diff, axis=1))))
            poses.append(CameraPose(r, c, err))
    poses.sort(key=lambda p: p.reprojection_error_px)
    return poses


def _refine_lm(
    object_points: FloatArray,
    image_points: FloatArray,
    camera: CameraModel,
    pose: CameraPose,
    criteria: tuple[int, int, float] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``solvePnPRefineLM`` from ``pose`` (OpenCV's criteria when None): (r_world_cam,
    camera centre)."""
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    img = np.asarray(image_points, dtype=np.float64).reshape(-1, 1, 2)
    rvec, tvec = rvec_tvec_from_pose(pose.r_world_cam, pose.position_m)
    args = (obj, img, camera.matrix, camera.dist_coeffs, rvec.reshape(3, 1), tvec.reshape(3, 1))
    if criteria is None:
        rvec_out, tvec_out = cv2.solvePnPRefineLM(*args)
    else:
        rvec_out, tvec_out = cv2.solvePnPRefineLM(*args, criteria)
    return pose_from_rvec_tvec(rvec_out, tvec_out)


def refine_pose(
    object_points: FloatArray, image_points: FloatArray, camera: CameraModel, pose: CameraPose
) -> CameraPose:
    """Levenberg-Marquardt refinement of a full 6-DoF pose on all points."""
    r, c = _refine_lm(object_points, image_points, camera, pose)
    if not _valid(r, c):
        return pose
    err = reprojection_error_px(object_points, image_points, camera, r, c)
    return CameraPose(r, c, err)


def free_tilt_rad(
    object_points: FloatArray,
    image_points: FloatArray,
    camera: CameraModel,
    pose: CameraPose,
    *,
    iterations: int = 3,
) -> tuple[float, float]:
    """The (roll, pitch) of the free 6-DoF pose that Levenberg-Marquardt reaches from
    ``pose`` in a few steps (from a pose fixed to a nearly right attitude, three have
    converged to a microradian: measured on rendered markers; half the time of a
    full :func:`refine_pose`, which also computes the reprojection error)."""
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, iterations, 1e-10)
    r, _ = _refine_lm(object_points, image_points, camera, pose, criteria)
    _, roll, pitch = camera_angles_from_rotation(r)
    return roll, pitch


def solve_epnp(
    object_points: FloatArray, image_points: FloatArray, camera: CameraModel
) -> CameraPose | None:
    """The paper's EPnP (``SOLVEPNP_EPNP``), no refinement; ``None`` if it fails."""
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 1, 3)
    img = np.asarray(image_points, dtype=np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec = cv2.solvePnP(
            obj, img, camera.matrix, camera.dist_coeffs, flags=cv2.SOLVEPNP_EPNP
        )
    except cv2.error:
        return None
    if not ok:
        return None
    r, c = pose_from_rvec_tvec(rvec, tvec)
    if not (np.all(np.isfinite(r)) and np.all(np.isfinite(c))):
        return None
    return CameraPose(r, c, reprojection_error_px(object_points, image_points, camera, r, c))


def rotation_angle_rad(a: FloatArray, b: FloatArray) -> float:
    """The angle of the rotation taking ``a`` to ``b``."""
    cos = (float(np.trace(np.asarray(a).T @ np.asarray(b))) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, cos)))


def _axis_angle_rad(u: FloatArray, v: FloatArray) -> float:
    cos = float(np.dot(u, v)) / (float(np.linalg.norm(u)) * float(np.linalg.norm(v)))
    return math.acos(max(-1.0, min(1.0, cos)))


DOWN_AXIS = np.array([0.0, 0.0, -1.0])


Resolution = Literal["single", "same", "attitude", "previous", "reprojection", "ambiguous"]


@dataclass(frozen=True, slots=True, eq=False)
class PoseChoice:
    """One of the two planar solutions, and how it was chosen.

    ``ambiguous`` is True when nothing decided between them (no attitude, no usable
    previous pose, reprojection errors within ``clear_ratio``): ``pose`` is then only the
    more level guess and ``alternative`` the other solution, either of which may be right.
    """

    pose: CameraPose
    alternative: CameraPose | None
    resolved_by: Resolution

    @property
    def ambiguous(self) -> bool:
        return self.resolved_by == "ambiguous"


def resolve_pose(
    candidates: Sequence[CameraPose],
    *,
    attitude_rad: tuple[float, float] | None = None,
    previous_r_world_cam: FloatArray | None = None,
    clear_ratio: float = 4.0,
    floor_px: float = 0.05,
    prior_max_rad: float = math.radians(10.0),
    same_rad: float = math.radians(1.0),
) -> PoseChoice | None:
    """Resolve the planar two-fold ambiguity, or say that it cannot be resolved.

    The two IPPE poses reproject almost equally well when the marker is small or seen
    nearly head-on, and then their tilts differ by a mirror about the line of sight. In
    order of trust:

    1. the IMU attitude: the solution whose tilt is closer to it;
    2. the previous pose of the same marker (30 fps: it moves by a degree or so between
       frames): the solution within ``prior_max_rad`` of it, if the other is clearly
       farther (twice as far, and 5 degrees more);
    3. the data: one solution reprojects ``clear_ratio`` times worse than the other (and
       than ``floor_px``). On real photographs a wrong solution reprojected 1.6 times
       *better* than the right one (``real-aruco/img_00.jpg``, marker 1), so a smaller
       ratio is no evidence;
    4. otherwise ``ambiguous``: the more level solution (a hovering drone over a floor
       marker) with the other as ``alternative``.
    """
    if not candidates:
        return None
    if len(candidates) == 1:
        return PoseChoice(candidates[0], None, "single")
    best, second = candidates[0], candidates[1]
    if rotation_angle_rad(best.r_world_cam, second.r_world_cam) < same_rad:
        return PoseChoice(best, None, "same")  # both refined to the same pose
    if attitude_rad is not None:
        # Compare tilts only (the IMU gives no yaw here): the world's down direction seen in
        # each camera frame, R^T (0, 0, -1), does not depend on yaw.
        down_cam_imu = camera_rotation_world(0.0, *attitude_rad).T @ DOWN_AXIS
        ranked = sorted(
            candidates, key=lambda p: _axis_angle_rad(p.r_world_cam.T @ DOWN_AXIS, down_cam_imu)
        )
        return PoseChoice(ranked[0], ranked[1], "attitude")
    if previous_r_world_cam is not None:
        prev = previous_r_world_cam
        ranked = sorted(candidates, key=lambda p: rotation_angle_rad(p.r_world_cam, prev))
        near = rotation_angle_rad(ranked[0].r_world_cam, prev)
        far = rotation_angle_rad(ranked[1].r_world_cam, prev)
        if near <= prior_max_rad and far >= 2.0 * near + math.radians(5.0):
            return PoseChoice(ranked[0], ranked[1], "previous")
    if second.reprojection_error_px >= clear_ratio * max(best.reprojection_error_px, floor_px):
        return PoseChoice(best, second, "reprojection")
    ranked = sorted(candidates, key=lambda p: _axis_angle_rad(p.optical_axis_world, DOWN_AXIS))
    return PoseChoice(ranked[0], ranked[1], "ambiguous")


def choose_pose(
    candidates: Sequence[CameraPose],
    *,
    attitude_rad: tuple[float, float] | None = None,
    previous_r_world_cam: FloatArray | None = None,
    clear_ratio: float = 4.0,
) -> CameraPose | None:
    """The pose :func:`resolve_pose` picks (its guess, when the choice is ambiguous)."""
    choice = resolve_pose(
        candidates,
        attitude_rad=attitude_rad,
        previous_r_world_cam=previous_r_world_cam,
        clear_ratio=clear_ratio,
    )
    return None if choice is None else choice.pose


def normalized_points(image_points: FloatArray, camera: CameraModel) -> FloatArray:
    """Undistorted normalised image coordinates (Nx2): ``K^-1 [u v 1]`` without distortion."""
    pts = np.asarray(image_points, dtype=np.float64).reshape(-1, 1, 2)
    if camera.has_distortion:
        out = cv2.undistortPoints(pts, camera.matrix, camera.dist_coeffs)
        return np.asarray(out.reshape(-1, 2), dtype=np.float64)
    p = pts.reshape(-1, 2)
    return np.column_stack(
        [(p[:, 0] - camera.cx_px) / camera.fx_px, (p[:, 1] - camera.cy_px) / camera.fy_px]
    )


def solve_with_attitude(
    object_points: FloatArray,
    image_points: FloatArray,
    camera: CameraModel,
    roll_rad: float,
    pitch_rad: float,
    *,
    iterations: int = 3,
) -> CameraPose | None:
    """Camera position and yaw with roll and pitch fixed to the IMU's.

    With the tilt ``T = D Rx(pitch) Ry(roll)`` known, each bearing ``b`` rotated to
    ``w = T b`` differs from the world bearing only by ``Rz(yaw)``. Intersecting it with
    the marker plane from unit height gives ``g = -w_xy / w_z``, and every planar point
    satisfies ``P_xy = C_xy + h Rz(yaw) g``: a 2-D similarity whose scale is the height,
    linear in ``(h cos yaw, h sin yaw, C_x, C_y)``. That least-squares solution weights
    the points by ground distance, so a few Gauss-Newton steps on the image residuals
    finish the job. Returns ``None`` if a point lies above the horizon.
    """
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    n = normalized_points(image_points, camera)
    if obj.shape[0] < 2 or obj.shape[0] != n.shape[0]:
        return None
    tilt = camera_rotation_world(0.0, roll_rad, pitch_rad)
    bearings = np.column_stack([n, np.ones(len(n))])
    w = bearings @ tilt.T
    if np.any(w[:, 2] > -1e-6):
        return None
    g = -w[:, :2] / w[:, 2:3]
    m = len(g)
    a = np.zeros((2 * m, 4))
    a[0::2, 0], a[0::2, 1], a[0::2, 2] = g[:, 0], -g[:, 1], 1.0
    a[1::2, 0], a[1::2, 1], a[1::2, 3] = g[:, 1], g[:, 0], 1.0
    rhs = obj[:, :2].reshape(-1)
    sol, *_ = np.linalg.lstsq(a, rhs, rcond=None)
    params = np.array(
        [sol[2], sol[3], math.hypot(sol[0], sol[1]), math.atan2(sol[1], sol[0])], dtype=np.float64
    )
    if params[2] <= 0.0:
        return None
    scale = np.array([camera.fx_px, camera.fy_px])

    def residuals(p: FloatArray) -> FloatArray:
        # Camera-frame points for each parameter row (batch, m, 3) -> residuals (batch, 2m).
        c, s = np.cos(p[:, 3]), np.sin(p[:, 3])
        rz = np.zeros((len(p), 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        r = rz @ tilt  # world <- cam
        centre = np.column_stack([p[:, 0], p[:, 1], p[:, 2]])
        d = obj[None, :, :] - centre[:, None, :]
        q = np.einsum("bji,bmj->bmi", r, d)  # R^T d
        proj = q[:, :, :2] / q[:, :, 2:3]
        residuals: FloatArray = ((proj - n[None]) * scale).reshape(len(p), -1)
        return residuals

    steps = np.diag([1e-6, 1e-6, 1e-6, 1e-6])
    for _ in range(iterations):
        batch = np.vstack([params, params + steps])
        res = residuals(batch)
        r0 = res[0]
        jac = ((res[1:] - r0) / 1e-6).T
        delta, *_ = np.linalg.lstsq(jac, -r0, rcond=None)
        params = params + delta
        if float(np.max(np.abs(delta))) < 1e-9:
            break
    if not (np.all(np.isfinite(params)) and params[2] > 0.0):
        return None
    r_world_cam = camera_rotation_world(float(params[3]), roll_rad, pitch_rad)
    centre = np.array([params[0], params[1], params[2]])
    err = reprojection_error_px(obj, image_points, camera, r_world_cam, centre)
    return CameraPose(r_world_cam, centre, err)


def position_sigma_m(
    object_points: FloatArray,
    camera: CameraModel,
    r_world_cam: FloatArray,
    position_m: FloatArray,
    corner_noise_px: float | ArrayLike,
    *,
    attitude_fixed: bool,
) -> float:
    """Predicted standard deviation (m, RMS over x, y, z) of the camera position solved from
    these points, for independent image noise of ``corner_noise_px`` on each coordinate
    (one value, or one per point: the corners of a smaller marker are worse).

    First-order propagation, ``sigma^2 (J^T J)^-1``, with J the Jacobian of the projected
    points with respect to the solved parameters: the camera position and yaw when the
    attitude is fixed, position and all three rotation angles otherwise. It is what makes a
    small marker's pose poor: the height goes with the marker's pixel size squared and,
    without the attitude, the tilt (and with it the lateral position, ``height x tilt``)
    is barely constrained by four corners a few pixels apart.
    """
    obj = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    r0 = np.asarray(r_world_cam, dtype=np.float64)
    c0 = np.asarray(position_m, dtype=np.float64).reshape(3)
    axes = [np.array([0.0, 0.0, 1.0])] if attitude_fixed else list(np.eye(3))
    step = 1e-6
    # Every perturbed pose's points in its camera frame, projected in one OpenCV call:
    # the pose itself, the position moved along x, y, z, and the camera turned about each
    # solved world axis (yaw: about the marker's z).
    rotations = [r0] * 4 + [np.asarray(cv2.Rodrigues(a * step)[0]) @ r0 for a in axes]
    centres = [c0] + [c0 + step * e for e in np.eye(3)] + [c0] * len(axes)
    cam_pts = np.concatenate([(obj - c) @ r for r, c in zip(rotations, centres, strict=True)])
    proj, _ = cv2.projectPoints(
        cam_pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.matrix, camera.dist_coeffs
    )
    flat = np.asarray(proj, dtype=np.float64).reshape(len(rotations), -1)
    cols = list((flat[1:] - flat[0]) / step)
    noise = np.broadcast_to(np.asarray(corner_noise_px, dtype=np.float64), (len(obj),))
    if not np.all(noise > 0.0):
        raise ValueError("corner_noise_px must be positive")
    # Whitened Jacobian: each point's rows divided by its noise (u and v alike).
    jac = np.column_stack(cols) / np.repeat(noise, 2)[:, None]
    jtj = jac.T @ jac
    if not np.all(np.isfinite(jtj)) or np.linalg.cond(jtj) > 1e15:
        return math.inf
    cov = np.linalg.inv(jtj)
    return float(math.sqrt(max(0.0, float(np.trace(cov[:3, :3])))))
