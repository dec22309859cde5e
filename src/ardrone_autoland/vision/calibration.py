"""Chessboard camera calibration (Zhang's method through ``cv2.calibrateCameraExtended``).

Besides the intrinsics, it reports what a user needs to trust them: the RMS and per-view
reprojection errors with outlier views flagged and the likely reason, how much of the
image the corners cover (distortion is only known where there were corners), and the
standard deviations of the intrinsics. :class:`ViewSelector` keeps only sharp, diverse
views from a live stream (``autoland calibrate --from-drone``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import structlog
from numpy.typing import NDArray

from ardrone_autoland.errors import CalibrationError
from ardrone_autoland.images import Image
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.imageops import polygon_area_px, to_gray

log = structlog.get_logger(__name__)

FloatArray = NDArray[np.float64]

# Views this many times worse than the median view are flagged (and at least this bad in px):
# a good set has all views within a factor of two of each other.
OUTLIER_FACTOR = 3.0
OUTLIER_MIN_PX = 0.5


def find_chessboard(
    image: Image, board: tuple[int, int] = (9, 6), *, window_px: int = 5, fast: bool = False
) -> FloatArray | None:
    """Inner corners (Nx2, row by row) refined with ``cornerSubPix``, or ``None``.

    ``window_px`` is cornerSubPix's half-window (OpenCV's sample uses 11); it must stay
    below half the smallest square or the window reaches the neighbouring corners.
    """
    gray = to_gray(image)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    if fast:
        flags |= cv2.CALIB_CB_FAST_CHECK
    ok, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    # OpenCV 4.x gives None when the board is not found, 5.x an empty array.
    if not ok or corners is None or np.asarray(corners).size != 2 * board[0] * board[1]:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-4)
    refined = cv2.cornerSubPix(gray, corners, (window_px, window_px), (-1, -1), criteria)
    return np.asarray(refined, dtype=np.float64).reshape(-1, 2)


def board_object_points(board: tuple[int, int], square_m: float) -> FloatArray:
    cols, rows = board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return np.column_stack([grid, np.zeros(len(grid))])


def min_square_px(corners: FloatArray, board: tuple[int, int]) -> float:
    """The shortest distance between neighbouring corners: the limit for the window."""
    cols, rows = board
    c = corners.reshape(rows, cols, 2)
    dx = np.linalg.norm(np.diff(c, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(c, axis=0), axis=2)
    return float(min(dx.min(), dy.min()))


def sharpness(image: Image, corners: FloatArray | None = None) -> float:
    """Mean absolute Laplacian over the board region, relative to its contrast.

    Contrast-normalised so that the same threshold works in dim and bright scenes; a
    defocused or motion-blurred board scores far lower than a sharp one.
    """
    gray = to_gray(image)
    if corners is not None:
        x0, y0 = np.floor(corners.min(axis=0)).astype(int)
        x1, y1 = np.ceil(corners.max(axis=0)).astype(int)
        h, w = gray.shape
        gray = gray[max(0, y0) : min(h, y1 + 1), max(0, x0) : min(w, x1 + 1)]
    if gray.size < 16:
        return 0.0
    lo, hi = np.percentile(gray, (5, 95))
    contrast = max(float(hi - lo), 1.0)
    lap = cv2.Laplacian(gray.astype(np.float32), cv2.CV_32F, ksize=1)
    return float(np.mean(np.abs(lap))) / contrast


def coverage(
    corner_sets: Sequence[FloatArray], image_size: tuple[int, int], grid: tuple[int, int] = (8, 6)
) -> tuple[float, NDArray[np.bool_]]:
    """Fraction of the cells of a ``grid`` (cols x rows) over the image hit by any corner."""
    w, h = image_size
    cols, rows = grid
    hit = np.zeros((rows, cols), dtype=bool)
    for corners in corner_sets:
        ix = np.clip((corners[:, 0] / w * cols).astype(int), 0, cols - 1)
        iy = np.clip((corners[:, 1] / h * rows).astype(int), 0, rows - 1)
        hit[iy, ix] = True
    return float(hit.mean()), hit


@dataclass(frozen=True, slots=True)
class ViewReport:
    name: str
    error_px: float
    min_square_px: float
    sharpness: float
    outlier: bool = False
    reason: str | None = None


@dataclass(frozen=True, slots=True)
class IntrinsicsStd:
    """One standard deviation of each intrinsic, from calibrateCameraExtended."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, ...]


@dataclass(frozen=True, slots=True, eq=False)
class CalibrationResult:
    camera: CameraModel
    rms_px: float
    views: tuple[ViewReport, ...]
    std: IntrinsicsStd
    coverage_fraction: float
    coverage_grid: NDArray[np.bool_]
    not_found: tuple[str, ...] = ()
    window_px: int = 5
    board: tuple[int, int] = (9, 6)
    square_m: float = 0.025
    warnings: tuple[str, ...] = field(default=())

    @property
    def outliers(self) -> tuple[ViewReport, ...]:
        return tuple(v for v in self.views if v.outlier)


def _outlier_reason(view: ViewReport, window_px: int, median_sharpness: float) -> str:
    # cornerSubPix needs a window holding only the two edges through its corner: once the
    # half-window exceeds ~0.4 of a square, it takes in the neighbouring squares' edges.
    if view.min_square_px < 2.5 * window_px:
        return (
            f"squares too small for the corner window: smallest square {view.min_square_px:.1f}"
            f" px against a {2 * window_px + 1} px window (half-window {window_px} px), so"
            " cornerSubPix reaches the neighbouring corners; use a smaller window"
            " (--window) or hold the board closer and less oblique"
        )
    if view.sharpness < 0.6 * median_sharpness:
        return "blurred (sharpness well below the other views): motion or focus blur"
    return "corners disagree with the model: a bent board, a mis-ordered corner grid or blur"


def calibrate_chessboard(
    images: Sequence[tuple[str, Image]],
    board: tuple[int, int] = (9, 6),
    square_m: float = 0.025,
    *,
    window_px: int = 5,
    fix_aspect_ratio: bool = False,
    min_views: int = 3,
) -> CalibrationResult:
    """Calibrate from named images of a chessboard with ``board`` inner corners.

    All images must have the same size. Views where the board is not found are listed in
    ``not_found``. Raises :class:`CalibrationError` with fewer than ``min_views`` views.
    """
    if not images:
        raise CalibrationError("no images given")
    size: tuple[int, int] | None = None
    names: list[str] = []
    corner_sets: list[FloatArray] = []
    sharp: list[float] = []
    not_found: list[str] = []
    for name, image in images:
        h, w = image.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise CalibrationError(
                f"{name}: image is {w}x{h}, the first one was {size[0]}x{size[1]}"
            )
        corners = find_chessboard(image, board, window_px=window_px)
        if corners is None:
            not_found.append(name)
            log.info("chessboard_not_found", view=name)
            continue
        names.append(name)
        corner_sets.append(corners)
        sharp.append(sharpness(image, corners))
    if len(corner_sets) < min_views or size is None:
        raise CalibrationError(
            f"the board was found in {len(corner_sets)} views; at least {min_views} are needed"
        )
    obj = board_object_points(board, square_m).astype(np.float32)
    object_points = [obj] * len(corner_sets)
    image_points = [c.astype(np.float32).reshape(-1, 1, 2) for c in corner_sets]
    flags = cv2.CALIB_FIX_ASPECT_RATIO if fix_aspect_ratio else 0
    k0 = np.eye(3)
    calibrate: Any = cv2.calibrateCameraExtended  # its stubs reject None for distCoeffs
    try:
        rms, k, dist, _rv, _tv, std_int, _std_ext, per_view = calibrate(
            object_points, image_points, size, k0, None, flags=flags
        )
    except cv2.error as exc:
        raise CalibrationError(f"calibrateCamera failed: {exc}") from exc
    camera = CameraModel.from_matrix(size[0], size[1], k, dist)
    errors = np.asarray(per_view, dtype=np.float64).ravel()
    median = float(np.median(errors))
    median_sharp = float(np.median(sharp))
    views: list[ViewReport] = []
    for name, err, corners, s in zip(names, errors, corner_sets, sharp, strict=True):
        v = ViewReport(name, float(err), min_square_px(corners, board), s)
        if err > OUTLIER_FACTOR * median and err > OUTLIER_MIN_PX:
            v = ViewReport(
                v.name,
                v.error_px,
                v.min_square_px,
                v.sharpness,
                True,
                _outlier_reason(v, window_px, median_sharp),
            )
        views.append(v)
    sd = np.asarray(std_int, dtype=np.float64).ravel().copy()
    if fix_aspect_ratio:
        # With CALIB_FIX_ASPECT_RATIO fx is fy times the fixed ratio, so OpenCV reports no
        # deviation for fx; it has the same relative uncertainty as fy, not none.
        sd[0] = sd[1] * float(k[0, 0]) / float(k[1, 1])
    std = IntrinsicsStd(
        float(sd[0]),
        float(sd[1]),
        float(sd[2]),
        float(sd[3]),
        tuple(float(x) for x in sd[4 : 4 + dist.size]),
    )
    frac, grid = coverage(corner_sets, size)
    warnings: list[str] = []
    if frac < 0.6:
        warnings.append(
            f"corners cover only {frac:.0%} of the image: move the board into the corners "
            "and edges, or the distortion there is extrapolated"
        )
    result = CalibrationResult(
        camera=camera,
        rms_px=float(rms),
        views=tuple(views),
        std=std,
        coverage_fraction=frac,
        coverage_grid=grid,
        not_found=tuple(not_found),
        window_px=window_px,
        board=board,
        square_m=square_m,
        warnings=tuple(warnings),
    )
    log.info(
        "camera_calibrated",
        views=len(views),
        rms_px=round(float(rms), 4),
        outliers=[v.name for v in result.outliers],
    )
    return result


def format_report(result: CalibrationResult) -> str:
    """A human-readable summary: RMS, per-view errors, coverage, intrinsics with std."""
    cam, sd = result.camera, result.std
    lines = [
        f"views used: {len(result.views)}"
        + (f"  (board not found in: {', '.join(result.not_found)})" if result.not_found else ""),
        f"RMS reprojection error: {result.rms_px:.3f} px  (corner half-window "
        f"{result.window_px} px)",
        "per-view error:",
    ]
    for v in result.views:
        mark = "  OUTLIER" if v.outlier else ""
        lines.append(
            f"  {v.name:<24} {v.error_px:6.3f} px  smallest square {v.min_square_px:5.1f} px"
            f"  sharpness {v.sharpness:.3f}{mark}"
        )
        if v.reason:
            lines.append(f"      likely reason: {v.reason}")
    grid = "\n".join("  " + "".join("#" if c else "." for c in row) for row in result.coverage_grid)
    lines += [f"coverage: {result.coverage_fraction:.0%} of the image", grid]
    dist = ", ".join(
        f"{d:.5f} ± {s:.5f}" for d, s in zip(cam.distortion, sd.distortion, strict=False)
    )
    lines += [
        f"image: {cam.width_px}x{cam.height_px}",
        f"fx = {cam.fx_px:.2f} ± {sd.fx_px:.2f} px   fy = {cam.fy_px:.2f} ± {sd.fy_px:.2f} px",
        f"cx = {cam.cx_px:.2f} ± {sd.cx_px:.2f} px   cy = {cam.cy_px:.2f} ± {sd.cy_px:.2f} px",
        f"distortion (k1, k2, p1, p2, k3): {dist}",
    ]
    lines += [f"warning: {w}" for w in result.warnings]
    return "\n".join(lines)


# --------------------------------------------------------------- live view selection


@dataclass(frozen=True, slots=True, eq=False)
class ViewDecision:
    accepted: bool
    reason: str
    sharpness: float = 0.0
    corners: FloatArray | None = None


def _view_descriptor(
    corners: FloatArray, board: tuple[int, int], size: tuple[int, int]
) -> FloatArray:
    """Where the board is, how big, and how it is tilted, each roughly in [0, 1]."""
    cols, rows = board
    c = corners.reshape(rows, cols, 2)
    w, h = size
    quad = np.array([c[0, 0], c[0, -1], c[-1, -1], c[-1, 0]])
    centre = quad.mean(axis=0) / np.array([w, h])
    scale = math.sqrt(polygon_area_px(quad)) / math.hypot(w, h)
    top = float(np.linalg.norm(quad[1] - quad[0]))
    bottom = float(np.linalg.norm(quad[2] - quad[3]))
    left = float(np.linalg.norm(quad[3] - quad[0]))
    right = float(np.linalg.norm(quad[2] - quad[1]))
    # Perspective: how much opposite sides differ (0 for a board facing the camera).
    tilt_x = (top - bottom) / max(top + bottom, 1e-9)
    tilt_y = (left - right) / max(left + right, 1e-9)
    angle = math.atan2(float(quad[1, 1] - quad[0, 1]), float(quad[1, 0] - quad[0, 0]))
    return np.array(
        [centre[0], centre[1], 2 * scale, 3 * tilt_x, 3 * tilt_y, 0.3 * math.sin(angle)]
    )


class ViewSelector:
    """Keeps sharp views that differ from the ones already kept (pure: images in)."""

    def __init__(
        self,
        board: tuple[int, int] = (9, 6),
        *,
        min_sharpness: float = 0.025,
        relative_sharpness: float = 0.6,
        min_novelty: float = 0.12,
        window_px: int = 5,
    ) -> None:
        self.board = board
        self.min_sharpness = min_sharpness
        self.relative_sharpness = relative_sharpness
        self._sharpness: list[float] = []
        self.min_novelty = min_novelty
        self.window_px = window_px
        self.views: list[Image] = []
        self._descriptors: list[FloatArray] = []

    def novelty(self, corners: FloatArray, size: tuple[int, int]) -> float:
        d = _view_descriptor(corners, self.board, size)
        if not self._descriptors:
            return math.inf
        return float(min(np.linalg.norm(d - other) for other in self._descriptors))

    def consider(self, image: Image) -> ViewDecision:
        """Accept ``image`` (and keep it) if the board is in it, sharp and new."""
        corners = find_chessboard(image, self.board, window_px=self.window_px, fast=True)
        if corners is None:
            return ViewDecision(False, "no board")
        s = sharpness(image, corners)
        # Absolute floor, and relative to the views kept so far: the scene sets the scale.
        limit = self.min_sharpness
        if len(self._sharpness) >= 3:
            limit = max(limit, self.relative_sharpness * float(np.median(self._sharpness)))
        if s < limit:
            return ViewDecision(False, f"blurred (sharpness {s:.3f} < {limit:.3f})", s, corners)
        h, w = image.shape[:2]
        nov = self.novelty(corners, (w, h))
        if nov < self.min_novelty:
            return ViewDecision(False, f"too similar to a kept view ({nov:.2f})", s, corners)
        self.views.append(image.copy())
        self._descriptors.append(_view_descriptor(corners, self.board, (w, h)))
        self._sharpness.append(s)
        return ViewDecision(True, "kept", s, corners)
