"""Sub-pixel marker corners from the four outer edges instead of the corner points.

``cornerSubPix`` (ArUco's CORNER_REFINE_SUBPIX) is biased on the convex corner of a
black square: the blurred apex pulls it 0.1 to 0.2 px inward and, for a square at an angle
to the pixel grid, sideways (a rotation of the marker by ~0.2 degree). Those biases make
the marker look smaller (height too large) and turn the yaw. Here each side of the outer
black border is located at many points along its length, where the intensity crosses
half-way between the dark border and the white quiet zone (unbiased for any symmetric
blur), a line is fitted to each side in undistorted pixel coordinates, and the corners are
the intersections of adjacent lines.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.vision.camera import CameraModel

FloatArray = NDArray[np.float64]


def _undistort_px(points: FloatArray, camera: CameraModel) -> FloatArray:
    if not camera.has_distortion:
        return points
    out = cv2.undistortPoints(
        points.reshape(-1, 1, 2), camera.matrix, camera.dist_coeffs, P=camera.matrix
    )
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def _distort_px(points: FloatArray, camera: CameraModel) -> FloatArray:
    if not camera.has_distortion:
        return points
    n = np.column_stack(
        [
            (points[:, 0] - camera.cx_px) / camera.fx_px,
            (points[:, 1] - camera.cy_px) / camera.fy_px,
            np.ones(len(points)),
        ]
    )
    out, _ = cv2.projectPoints(
        n.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.matrix, camera.dist_coeffs
    )
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def refine_corners_from_edges(
    gray: NDArray[np.uint8],
    corners_px: FloatArray,
    camera: CameraModel,
    *,
    cells: int = 7,
    min_contrast: float = 20.0,
) -> FloatArray | None:
    """Corners (4x2, same order) from line fits to the marker's outer edges, or ``None``.

    ``cells`` is the marker's width in cells including its black border (7 for
    ARUCO_ORIGINAL); the edge profile stays within a third of a cell so it never reaches
    the code cells inside. ``None`` when an edge has too little contrast or too few
    usable points (the caller keeps the cornerSubPix corners).
    """
    c = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    h, w = gray.shape[:2]
    sides = np.roll(c, -1, axis=0) - c  # side i runs from corner i to corner i+1
    lengths = np.hypot(sides[:, 0], sides[:, 1])
    if lengths.min() < 8.0:
        return None
    dirs = sides / lengths[:, None]
    nrms = np.column_stack([-dirs[:, 1], dirs[:, 0]])
    mids = c + sides / 2
    outward = np.sum(nrms * (mids - c.mean(axis=0)), axis=1) >= 0
    nrms[~outward] *= -1.0  # towards the quiet zone
    # All four sides sampled in one remap: the same sample count and profile for each.
    reach = float(np.clip(0.3 * lengths.min() / cells, 1.5, 4.0))
    n_samples = int(np.clip(lengths.min() / 2.0, 6, 48))
    s = np.linspace(0.12, 0.88, n_samples)
    offsets = np.arange(-reach, reach + 1e-9, 0.25)
    base = c[:, None, :] + s[None, :, None] * sides[:, None, :]  # (4, n, 2)
    pts = base[:, :, None, :] + offsets[None, None, :, None] * nrms[:, None, None, :]
    mx = pts[..., 0].reshape(4 * n_samples, -1).astype(np.float32)
    my = pts[..., 1].reshape(4 * n_samples, -1).astype(np.float32)
    if mx.min() < 0 or my.min() < 0 or mx.max() > w - 1 or my.max() > h - 1:
        return None  # an edge at the image border: its profile is cut
    prof = np.asarray(
        cv2.remap(np.asarray(gray, dtype=np.float32), mx, my, cv2.INTER_LINEAR), np.float64
    )
    k = max(1, len(offsets) // 6)
    dark = prof[:, :k].mean(axis=1)
    light = prof[:, -k:].mean(axis=1)
    contrast = light - dark
    ok = contrast > min_contrast
    # Edge position by the area method: for a monotone step of any symmetric blur (and for
    # a pixel-area-sampled step under linear interpolation) the edge sits at ``t_end -
    # integral of the normalised profile``. Unlike a half-level crossing it has no bias
    # depending on where the edge falls between pixel centres.
    norm = (prof - dark[:, None]) / np.where(ok, contrast, 1.0)[:, None]
    step = offsets[1] - offsets[0]
    area = (norm.sum(axis=1) - 0.5 * (norm[:, 0] + norm[:, -1])) * step
    t = (offsets[-1] - area).reshape(4, n_samples)
    good = ok.reshape(4, n_samples) & (np.abs(t) < reach)
    edge_all = base + t[:, :, None] * nrms[:, None, :]
    lines: list[tuple[FloatArray, FloatArray]] = []  # (point, unit direction), undistorted
    for i in range(4):
        if good[i].sum() < max(4, n_samples // 3):
            return None
        e = _undistort_px(edge_all[i][good[i]], camera)
        line = _fit_line(e)
        # One robust pass: drop points far off the line (a nick, a specular glint).
        resid = (e - line[0]) @ np.array([-line[1][1], line[1][0]])
        keep = np.abs(resid) < max(0.3, 3.0 * float(np.std(resid)))
        if keep.sum() >= 4 and not keep.all():
            line = _fit_line(e[keep])
        lines.append(line)
    out = np.zeros((4, 2))
    for i in range(4):
        # Corner i is where side i-1 (ending at it) meets side i (starting at it).
        p1, d1 = lines[(i - 1) % 4]
        p2, d2 = lines[i]
        m = np.column_stack([d1, -d2])
        if abs(np.linalg.det(m)) < 1e-6:
            return None
        t = np.linalg.solve(m, p2 - p1)
        out[i] = p1 + t[0] * d1
    out = _distort_px(out, camera)
    # A refinement that moves a corner by more than a third of a cell went wrong.
    if np.max(np.linalg.norm(out - c, axis=1)) > max(1.5, 0.35 * _side(c) / cells):
        return None
    return out


def _fit_line(points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Total least squares: the centroid and the principal direction (2x2 eigenproblem)."""
    mean = points.mean(axis=0)
    d = points - mean
    sxx, syy, sxy = float(d[:, 0] @ d[:, 0]), float(d[:, 1] @ d[:, 1]), float(d[:, 0] @ d[:, 1])
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    return mean, np.array([math.cos(angle), math.sin(angle)])


def _side(c: FloatArray) -> float:
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
