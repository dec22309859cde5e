"""ArUco marker detection (OpenCV objdetect) and the camera pose over a marker or a pad.

The paper's pipeline (adaptive threshold, Suzuki contours, quadrilaterals, perspective
removal, Otsu, code and rotation, sub-pixel corners) is what ``cv2.aruco.ArucoDetector``
does; the differences that matter for accuracy are here: sub-pixel corner refinement is
switched on (OpenCV's default, none, leaves the corners on the dark side of the edge, which
shrinks the marker and inflates the height), the pose comes from IPPE_SQUARE with its
two-fold ambiguity resolved, and with the IMU attitude the tilt is fixed and only position
and yaw are solved.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
import structlog
from numpy.typing import NDArray

from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.corners import refine_quads_from_edges
from ardrone_autoland.vision.dictionaries import (
    DictionarySpec,
    aruco_dictionary,
    dictionary_label,
)
from ardrone_autoland.vision.imageops import detected_ids, polygon_size_px, to_gray
from ardrone_autoland.vision.pose import (
    CameraPose,
    PoseChoice,
    free_tilt_rad,
    marker_object_points,
    position_sigma_m,
    project_points,
    refine_pose,
    reprojection_error_px,
    resolve_pose,
    solve_epnp,
    solve_ippe_square,
    solve_with_attitude,
)

log = structlog.get_logger(__name__)

FloatArray = NDArray[np.float64]
PoseMethod = Literal["ippe_square", "epnp"]
CornerRefinement = Literal["edges", "subpix", "none"]


def marker_bits(dictionary: DictionarySpec, marker_id: int) -> NDArray[np.uint8]:
    """The marker's cells including its one-cell black border: 1 = white, 0 = black."""
    d = aruco_dictionary(dictionary)
    if not 0 <= marker_id < d.bytesList.shape[0]:
        raise ValueError(
            f"marker id {marker_id} not in {dictionary_label(dictionary)} "
            f"(0..{d.bytesList.shape[0] - 1})"
        )
    cells = d.markerSize + 2
    img = cv2.aruco.generateImageMarker(d, marker_id, cells, borderBits=1)
    return (np.asarray(img) > 127).astype(np.uint8)


# ------------------------------------------------------------------------------ pad


@dataclass(frozen=True, slots=True)
class PadMarker:
    """One marker of a pad: its id, its side (black border included) and its centre."""

    marker_id: int
    size_m: float
    center_xy_m: tuple[float, float]


@dataclass(frozen=True, slots=True)
class LandingPad:
    """Several coplanar markers with a known layout, reported as one pose.

    The pad frame is the frame of its first (main) marker: origin at its centre, axes along
    its axes. All markers share the orientation of the main one.
    """

    markers: tuple[PadMarker, ...]

    @classmethod
    def default(
        cls,
        main_id: int = 7,
        main_size_m: float = 0.13,
        small_size_m: float = 0.02,
        gap_m: float = 0.008,
        per_side: int = 3,
        first_small_id: int = 100,
        *,
        nested: bool = False,
        nested_cells: float = 0.6,
        dictionary: DictionarySpec = "ARUCO_ORIGINAL",
    ) -> LandingPad:
        """The main marker ringed by small ones: ``per_side`` along each edge plus the four
        corners (ids from ``first_small_id``, clockwise from the top-left corner).

        Below ~0.25 m the 13 cm marker no longer fits the 640x360 bottom image; the ring,
        ``gap_m`` outside its edge, keeps a pose at 0.22 m at most yaws and at 0.20 m in
        two views of three (none near 45 degrees: the view's short side, 10.5 cm at 0.2 m,
        then leaves no room beside the main marker). ``nested=True`` adds one more marker
        (the next id after the ring) inside the main marker's largest square of white
        code cells, ``nested_cells`` of a cell wide per cell of that square over two (see
        :func:`nested_marker`): a pose at 0.16-0.20 m at any yaw, for a few percent of the
        main marker's decodes at 0.3-0.5 m (docs/vision.md has the measurements).
        """
        offset = main_size_m / 2 + gap_m + small_size_m / 2
        # Positions along one side, spread over the main marker's edge.
        span = main_size_m - small_size_m
        along = (
            [0.0]
            if per_side == 1
            else [-span / 2 + i * span / (per_side - 1) for i in range(per_side)]
        )
        ring: list[tuple[float, float]] = [(-offset, offset)]
        ring += [(a, offset) for a in along] + [(offset, offset)]
        ring += [(offset, -a) for a in along] + [(offset, -offset)]
        ring += [(-a, -offset) for a in along] + [(-offset, -offset)]
        ring += [(-offset, a) for a in along]
        small = tuple(PadMarker(first_small_id + i, small_size_m, xy) for i, xy in enumerate(ring))
        main = PadMarker(main_id, main_size_m, (0.0, 0.0))
        if not nested:
            return cls((main, *small))
        inner = nested_marker(main, first_small_id + len(ring), dictionary, nested_cells)
        if inner is None:
            raise ValueError(
                f"marker {main_id} of {dictionary_label(dictionary)} has no 2x2 square of "
                "white cells to nest a marker in"
            )
        return cls((main, *small, inner))

    @property
    def main(self) -> PadMarker:
        return self.markers[0]

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.marker_id for m in self.markers)

    def marker(self, marker_id: int) -> PadMarker | None:
        for m in self.markers:
            if m.marker_id == marker_id:
                return m
        return None

    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the markers (without quiet zone)."""
        xs = [m.center_xy_m[0] + s * m.size_m / 2 for m in self.markers for s in (-1, 1)]
        ys = [m.center_xy_m[1] + s * m.size_m / 2 for m in self.markers for s in (-1, 1)]
        return min(xs), max(xs), min(ys), max(ys)


def nested_marker(
    main: PadMarker,
    marker_id: int,
    dictionary: DictionarySpec = "ARUCO_ORIGINAL",
    cells: float = 0.6,
) -> PadMarker | None:
    """A marker inside the largest square of white code cells of ``main`` (the idea of the
    ArUco "fractal" and nested AprilTag pads), or ``None`` if there is no 2x2 one.

    Its side is ``cells`` of a cell per cell of that square over two. ArUco reads each of
    the main marker's bits from the whole cell, so the nested marker must leave the cells
    it sits on mostly white: at 1 cell (a quarter of each of four cells black-bordered)
    the main marker failed to decode in up to 70 % of views at 0.7 m; at 0.6 cell, in a
    few percent at 0.3-0.5 m and never from 0.7 m up (rendered views, docs/vision.md).
    """
    bits = marker_bits(dictionary, main.marker_id)
    n = bits.shape[0]
    for k in range(n - 2, 1, -1):  # the code cells, inside the one-cell black border
        for r in range(1, n - k):
            for c in range(1, n - k):
                if bits[r : r + k, c : c + k].all():
                    cell_m = main.size_m / n
                    x = main.center_xy_m[0] - main.size_m / 2 + (c + k / 2) * cell_m
                    y = main.center_xy_m[1] + main.size_m / 2 - (r + k / 2) * cell_m
                    return PadMarker(marker_id, cells * k / 2 * cell_m, (x, y))
    return None


# ----------------------------------------------------------------------- observation


@dataclass(frozen=True, slots=True, eq=False)
class MarkerObservation:
    """One marker (or pad) seen in one image, with the camera pose over it.

    ``camera_position_m`` is the camera centre in the marker frame (the paper's eq. 17):
    x, y in the marker plane along the marker's axes, z the height above it. ``yaw_rad``,
    ``roll_rad`` and ``pitch_rad`` are the camera angles of
    :func:`ardrone_autoland.geometry.camera_rotation_world` (eq. 18). ``quality`` is in
    [0, 1]; ``reliable`` is False when the reprojection error or the marker size makes the
    pose doubtful. ``marker_ids`` lists the pad markers that were used.
    ``position_error_m`` is the predicted bound (three standard deviations, RMS over x, y,
    z) on the position error, from the corners' geometry and
    :meth:`MarkerDetector.corner_noise_for_px`.

    ``ambiguous`` is True when the planar two-fold ambiguity could not be resolved (no
    attitude given, no recent pose of this marker, both solutions reprojecting alike: see
    :func:`~ardrone_autoland.vision.pose.resolve_pose`); the pose is then the more level
    solution and ``alternative_*`` the other one. See :attr:`ambiguity_m`.
    """

    marker_id: int
    corners_px: FloatArray
    camera_position_m: tuple[float, float, float]
    yaw_rad: float
    roll_rad: float
    pitch_rad: float
    reprojection_error_px: float
    size_px: float
    quality: float
    reliable: bool = True
    r_world_cam: FloatArray = field(default_factory=lambda: np.eye(3))
    marker_ids: tuple[int, ...] = ()
    attitude_fixed: bool = False
    position_error_m: float = math.nan
    ambiguous: bool = False
    alternative_position_m: tuple[float, float, float] | None = None
    alternative_yaw_rad: float = math.nan
    alternative_reprojection_error_px: float = math.nan
    alternative_r_world_cam: FloatArray | None = None
    # With the attitude fixed: the free 6-DoF pose's (roll, pitch), refined from the fixed
    # one, less the attitude fixed; what the image says the given attitude is off by
    # (noisy frame to frame; estimation/tilt.py takes its median). None: not measured.
    tilt_residual_rad: tuple[float, float] | None = None

    @property
    def height_m(self) -> float:
        return self.camera_position_m[2]

    @property
    def ambiguity_m(self) -> float:
        """How far apart the two planar solutions put the camera (0 when not ambiguous).

        An ambiguous fix is ``reliable=False``, its ``quality`` is quartered and its
        ``position_error_m`` is at least this: a filter should inflate its measurement
        variance by ``ambiguity_m ** 2`` (or skip it while it has an estimate), never take
        it at full weight.
        """
        if not self.ambiguous or self.alternative_position_m is None:
            return 0.0
        return float(
            np.linalg.norm(np.subtract(self.camera_position_m, self.alternative_position_m))
        )


# The window around the last markers (MarkerDetector's search_window): at least this
# margin on every side (at 30 fps a drone moving 1 m/s at 1 m shifts its view by ~25 px
# a frame), and not used when it would cover more than this fraction of the image.
WINDOW_MARGIN_PX = 32.0
WINDOW_MAX_FRACTION = 0.7


def _macroblock_padded(size_px: int, padded_px: int) -> bool:
    # Either the size itself (a multiple of 16 already) or rounded up to one.
    return padded_px in (size_px, -(-size_px // 16) * 16)


class MarkerDetector:
    """Detect markers and compute the camera pose over them.

    The detector remembers the last accepted rotation per marker to resolve the IPPE
    ambiguity in the next frame, and where the markers were (call :meth:`reset` between
    unrelated images). With ``search_window`` (the default), :meth:`detect` first looks
    for the markers of the frame before in a window around them (half the marker's side on
    every side, at least ``WINDOW_MARGIN_PX``) and takes that result only if it holds
    what the whole frame would give: the configured marker (or enough of the pad), or,
    with any id accepted, every marker of the frame before, each clear of the window's
    edges; otherwise, and every ``full_frame_every_frames`` frames with any id accepted,
    the whole frame is searched. Inside the window the thresholding, contours and corners
    are those of the whole frame, so a marker found there has the corners the whole frame
    gives it, to the bit (with ``corner_refinement="subpix"``, to the float32 rounding of
    ArUco's sub-pixel step at the window's coordinates, 1e-5 px); what a window cannot
    see is a marker of another id appearing elsewhere, which with any id accepted is
    reported at most ``full_frame_every_frames`` frames late (with ``marker_id`` or a pad,
    other ids are not reported anyway).
    """

    def __init__(
        self,
        camera: CameraModel,
        *,
        marker_size_m: float = 0.13,
        dictionary: DictionarySpec = "ARUCO_ORIGINAL",
        marker_id: int | None = None,
        pad: LandingPad | None = None,
        method: PoseMethod = "ippe_square",
        max_reprojection_error_px: float = 1.5,
        reject_reprojection_error_px: float = 5.0,
        min_size_px: float = 20.0,
        corner_refinement_win_px: int = 5,
        corner_refinement: CornerRefinement = "edges",
        corner_noise_px: float = 0.1,
        corner_noise_cell_px: float = 2.5,
        pad_accuracy_m: float = 0.01,
        fast_threshold_window_px: int = 7,
        ambiguity_ratio: float = 4.0,
        prior_max_age_frames: int = 15,
        search_window: bool = True,
        full_frame_every_frames: int = 15,
    ) -> None:
        if marker_size_m <= 0:
            raise ValueError("marker_size_m must be positive")
        if method not in ("ippe_square", "epnp"):
            raise ValueError(f"unknown pose method {method!r}")
        self.camera = camera
        self.marker_size_m = marker_size_m
        self.dictionary = dictionary
        self.dictionary_name = dictionary_label(dictionary)
        self.marker_id = marker_id
        self.pad = pad
        self.method: PoseMethod = method
        self.max_reprojection_error_px = max_reprojection_error_px
        self.reject_reprojection_error_px = reject_reprojection_error_px
        self.min_size_px = min_size_px
        # Corner noise model (see corner_noise_for_px): corner_noise_px at
        # corner_noise_cell_px pixels per code cell, growing as the cube of 1 / cell size.
        self.corner_noise_px = corner_noise_px
        self.corner_noise_cell_px = corner_noise_cell_px
        # A pad pose resting on small markers alone must be good to this (3 sigma), or it
        # is not reported: see _detect_pad.
        self.pad_accuracy_m = pad_accuracy_m
        if corner_refinement not in ("edges", "subpix", "none"):
            raise ValueError(f"unknown corner refinement {corner_refinement!r}")
        if fast_threshold_window_px < 0 or fast_threshold_window_px in (1, 2):
            raise ValueError(
                "fast_threshold_window_px must be 0 (off) or an odd size of at least 3, "
                f"got {fast_threshold_window_px}"
            )
        self.corner_refinement: CornerRefinement = corner_refinement
        self.corner_refinement_win_px = corner_refinement_win_px
        params = cv2.aruco.DetectorParameters()
        # "subpix" is ArUco's own CORNER_REFINE_SUBPIX and "none" OpenCV's default, both
        # kept to measure what the edge refinement buys. "edges" asks ArUco for its raw
        # corners: the edge fit needs only a seed within a pixel or so, and cornerSubPix
        # is run here, on the markers whose edges cannot be fitted (see detect_corners).
        params.cornerRefinementMethod = (
            cv2.aruco.CORNER_REFINE_SUBPIX
            if corner_refinement == "subpix"
            else cv2.aruco.CORNER_REFINE_NONE
        )
        params.cornerRefinementWinSize = corner_refinement_win_px
        # OpenCV's 0.125 drops a whole marker when its code holds a large black quad (id 7
        # of ARUCO_ORIGINAL does) whose corners come within 12.5 % of the outer square's:
        # the wrong candidate of the pair survives and fails to decode. 0.05 keeps both
        # candidates apart; duplicates of an id are resolved below.
        params.minMarkerDistanceRate = 0.05
        params.cornerRefinementMinAccuracy = 0.01
        params.cornerRefinementMaxIterations = 50
        aruco_dict = aruco_dictionary(dictionary)
        self._cells = int(aruco_dict.markerSize) + 2
        self._aruco = cv2.aruco.ArucoDetector(aruco_dict, params)
        # The fast pass: one adaptive-threshold window instead of OpenCV's three (3, 13 and
        # 23 px), a third of the cost of detectMarkers, which is most of a frame's time.
        # The full pass runs only when it finds nothing wanted (see detect_corners).
        self.fast_threshold_window_px = fast_threshold_window_px
        self._aruco_fast: cv2.aruco.ArucoDetector | None = None
        if fast_threshold_window_px and corner_refinement == "edges":
            fast = cv2.aruco.DetectorParameters()
            for name in (
                "cornerRefinementMethod",
                "cornerRefinementWinSize",
                "minMarkerDistanceRate",
            ):
                setattr(fast, name, getattr(params, name))
            fast.adaptiveThreshWinSizeMin = fast_threshold_window_px
            fast.adaptiveThreshWinSizeMax = fast_threshold_window_px
            self._aruco_fast = cv2.aruco.ArucoDetector(aruco_dict, fast)
        self._subpix_criteria = (
            cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER,
            params.cornerRefinementMaxIterations,
            params.cornerRefinementMinAccuracy,
        )
        # Counters for the benchmark and the docs: markers refined from their edges, and
        # why the others fell back to cornerSubPix; frames that needed the full pass.
        self.refinement_counts: dict[str, int] = {}
        self.full_pass_frames = 0
        # The planar ambiguity: one solution must reproject ambiguity_ratio times worse to
        # lose on the data alone; a marker's pose of at most prior_max_age_frames detect()
        # calls ago (0.5 s at 30 fps by default) is the prior for the next.
        if ambiguity_ratio < 1.0 or prior_max_age_frames < 0:
            raise ValueError("ambiguity_ratio must be >= 1 and prior_max_age_frames >= 0")
        self.ambiguity_ratio = ambiguity_ratio
        self.prior_max_age_frames = prior_max_age_frames
        self._previous: dict[int, tuple[int, FloatArray]] = {}
        self._frame = 0
        self._scaled: dict[tuple[int, int], CameraModel] = {}
        if full_frame_every_frames < 1:
            raise ValueError("full_frame_every_frames must be >= 1")
        self.search_window = search_window
        self.full_frame_every_frames = full_frame_every_frames
        # Where the markers of the last detect() call were: (frame, image shape, window,
        # ids), and the last frame the whole image was searched; frames the window served.
        self._seen: tuple[int, tuple[int, int], tuple[int, int, int, int], set[int]] | None
        self._seen = None
        self._last_full_frame = 0
        self.window_frames = 0

    def corner_noise_for_px(self, size_px: float) -> float:
        """Expected corner error (px, each coordinate) of a marker ``size_px`` wide.

        Measured on the fake drone's renders (noise, motion blur) as the spread of pose
        errors over the predicted spread for 1 px: about 0.01 px at 40-70 px, 0.05 px at
        23 px, 0.1 px at 17 px and 0.3-0.8 px at 12-14 px (ARUCO_ORIGINAL, 7 cells). Below
        about 2.5 px per cell the blur mixes the black border with the code cells next to
        it and the edges drift; the cube of 1 / cell size follows that (0.007, 0.04, 0.1,
        0.2-0.3 px), with a floor of a fifth of ``corner_noise_px`` for large markers,
        whose real-camera corners are worse than the renderer's.
        """
        cell_px = max(size_px, 1e-9) / self._cells
        scaled = self.corner_noise_px * (self.corner_noise_cell_px / cell_px) ** 3
        return max(self.corner_noise_px / 5.0, scaled)

    def reset(self) -> None:
        """Forget the previous poses (used to resolve the planar ambiguity) and where the
        markers were (the next frame is searched whole)."""
        self._previous.clear()
        self._seen = None

    def _prior(self, key: int) -> FloatArray | None:
        seen = self._previous.get(key)
        if seen is None or self._frame - seen[0] > self.prior_max_age_frames:
            return None
        return seen[1]

    def _remember(self, key: int, choice: PoseChoice | None, pose: CameraPose | None) -> None:
        # Only a resolved pose becomes the prior: an ambiguous guess would make itself right.
        if pose is not None and (choice is None or not choice.ambiguous):
            self._previous[key] = (self._frame, pose.r_world_cam)

    def _camera_for(self, image: NDArray[np.uint8]) -> CameraModel:
        h, w = image.shape[:2]
        if (w, h) == self.camera.size_px:
            return self.camera
        if (w, h) not in self._scaled:
            cam = self.camera
            if _macroblock_padded(cam.width_px, w) and _macroblock_padded(cam.height_px, h):
                # The 2.0 encodes 640x360 as 640x368 (whole 16-px macroblocks); a decoder
                # that ignores the SPS cropping hands over the padded frame. The extra rows
                # are below the picture, so the intrinsics are those of the picture.
                self._scaled[(w, h)] = dataclasses.replace(cam, width_px=w, height_px=h)
            else:
                self._scaled[(w, h)] = cam.scaled(w, h)
        return self._scaled[(w, h)]

    def detect_corners(
        self, image: NDArray[np.uint8], camera: CameraModel | None = None
    ) -> list[tuple[int, FloatArray]]:
        """``(id, corners 4x2)`` of every decoded marker, sub-pixel refined.

        ArUco's raw corners seed the edge-line refinement (see
        :mod:`ardrone_autoland.vision.corners`); where that cannot run (an edge at the
        image border, low contrast) ``cornerSubPix`` refines them instead, as ArUco's
        CORNER_REFINE_SUBPIX would. Detection is a fast pass with one threshold window,
        then OpenCV's full three-window pass if the fast one found nothing wanted.
        """
        return self._corners(image, camera, pad_only=False)

    def _corners(
        self,
        image: NDArray[np.uint8],
        camera: CameraModel | None,
        *,
        pad_only: bool,
        window: bool = False,
    ) -> list[tuple[int, FloatArray]]:
        # pad_only: only the markers _detect_pad will use are refined (at 0.5-1.2 m the
        # ring's 14-28 px markers are left out beside the main marker: refining them was
        # most of a pad frame's time). window: detect()'s search near the last markers.
        gray = to_gray(image)
        windowed = self._search_window(gray) if window and self.search_window else None
        if windowed is not None:
            best = windowed
            self.window_frames += 1
        else:
            self._last_full_frame = self._frame
            best = self._quads(gray, self._aruco_fast) if self._aruco_fast is not None else {}
            if not self._wanted(best, gray.shape):
                if self._aruco_fast is not None:
                    self.full_pass_frames += 1
                best = self._quads(gray, self._aruco)
        if window:
            self._remember_window(best, gray.shape)
        if pad_only and self.pad is not None:
            pad = self.pad
            ids = [k for k in best if pad.marker(k) is not None]
            used = self._pad_keep(ids, [polygon_size_px(best[k]) for k in ids])
            best = {k: best[k] for k, u in zip(ids, used, strict=True) if u}
        if not best or self.corner_refinement != "edges":
            return list(best.items())
        cam = camera if camera is not None else self._camera_for(image)
        keys = list(best)
        quads = np.stack([best[k] for k in keys])
        refined, why = refine_quads_from_edges(gray, quads, cam, cells=self._cells)
        # ArUco's raw corners can be a pixel off; the edge profiles, centred on them, then
        # sit off-centre and their dark and light levels take in some of the blurred edge.
        # A second fit from the first one's corners is centred (and seed-independent:
        # within 0.01 px of the fit seeded by cornerSubPix on rendered markers).
        again = [i for i, w in enumerate(why) if not w]
        if again:
            second, why2 = refine_quads_from_edges(gray, refined[again], cam, cells=self._cells)
            for j, i in enumerate(again):
                if not why2[j]:
                    refined[i] = second[j]
        out: list[tuple[int, FloatArray]] = []
        for i, key in enumerate(keys):
            reason = why[i] or "edges"
            self.refinement_counts[reason] = self.refinement_counts.get(reason, 0) + 1
            out.append((key, refined[i] if not why[i] else self._subpix(gray, quads[i])))
        return out

    def _search_window(self, gray: NDArray[np.uint8]) -> dict[int, FloatArray] | None:
        """The markers found in the window around the last ones, if that is what the
        whole frame would give (see the class docstring); None: search the whole frame."""
        seen = self._seen
        if seen is None:
            return None
        frame, shape, (x0, y0, x1, y1), ids = seen
        any_id = self.marker_id is None and self.pad is None
        if frame != self._frame - 1 or shape != gray.shape[:2]:
            return None
        if any_id and self._frame - self._last_full_frame >= self.full_frame_every_frames:
            return None
        h, w = shape
        detector = self._aruco_fast if self._aruco_fast is not None else self._aruco
        # Thresholding near the window's edges differs from the whole frame's within half
        # the largest threshold window; a quad that far in sees the same pixels.
        params = detector.getDetectorParameters()
        reach = max(4.0, params.adaptiveThreshWinSizeMax / 2.0 + 2.0)
        found = self._quads(np.ascontiguousarray(gray[y0:y1, x0:x1]), detector)
        shift = np.array([x0, y0], dtype=np.float64)
        clear: dict[int, FloatArray] = {}
        for key, quad in found.items():
            q = quad + shift
            # A quad near an edge of the window that is not the image's own edge may be
            # cut (or an inner quad of the code): the whole frame decides.
            gap = max(reach, 0.25 * polygon_size_px(q))
            if (
                (x0 > 0 and q[:, 0].min() - x0 < gap)
                or (y0 > 0 and q[:, 1].min() - y0 < gap)
                or (x1 < w and x1 - 1 - q[:, 0].max() < gap)
                or (y1 < h and y1 - 1 - q[:, 1].max() < gap)
            ):
                continue
            clear[key] = q
        if any_id:
            return clear if ids <= set(clear) else None
        return clear if self._wanted(clear, gray.shape) else None

    def _remember_window(self, found: dict[int, FloatArray], shape: tuple[int, ...]) -> None:
        """The window for the next frame: around the markers that count, half their side (at
        least WINDOW_MARGIN_PX) on every side; none if it would be most of the image."""
        if self.pad is not None:
            keep = [q for k, q in found.items() if self.pad.marker(k) is not None]
        elif self.marker_id is not None:
            keep = [found[self.marker_id]] if self.marker_id in found else []
        else:
            keep = list(found.values())
        if not keep:
            self._seen = None
            return
        pts = np.vstack(keep)
        margin = max(WINDOW_MARGIN_PX, 0.5 * max(polygon_size_px(q) for q in keep))
        h, w = shape[:2]
        x0 = max(0, math.floor(float(pts[:, 0].min()) - margin))
        y0 = max(0, math.floor(float(pts[:, 1].min()) - margin))
        x1 = min(w, math.ceil(float(pts[:, 0].max()) + margin) + 1)
        y1 = min(h, math.ceil(float(pts[:, 1].max()) + margin) + 1)
        if (x1 - x0) * (y1 - y0) > WINDOW_MAX_FRACTION * w * h:
            self._seen = None  # no cheaper than the whole frame
            return
        self._seen = (self._frame, (h, w), (x0, y0, x1, y1), set(found))

    def _quads(
        self, gray: NDArray[np.uint8], detector: cv2.aruco.ArucoDetector
    ) -> dict[int, FloatArray]:
        corners, raw_ids, _rejected = detector.detectMarkers(gray)
        ids = detected_ids(raw_ids)
        if ids.size == 0 or corners is None or len(corners) != ids.size:
            return {}
        # One quad per id: the largest (a code's inner black quad can decode as well).
        best: dict[int, FloatArray] = {}
        for raw_id, c in zip(ids, corners, strict=True):
            quad = np.asarray(c, dtype=np.float64).reshape(4, 2)
            key = int(raw_id)
            if key not in best or polygon_size_px(quad) > polygon_size_px(best[key]):
                best[key] = quad
        return best

    def _wanted(self, found: dict[int, FloatArray], shape: tuple[int, ...]) -> bool:
        # Whether the fast pass found what detect() would use; if not, the full pass runs,
        # so a frame the fast pass misses costs 1.3x, never a lost marker.
        if self.pad is not None:
            return self._pad_found(found, shape)
        if self.marker_id is not None:
            return self.marker_id in found
        return bool(found)

    def _pad_found(self, found: dict[int, FloatArray], shape: tuple[int, ...]) -> bool:
        """Whether the fast pass found enough of the pad: its main marker, or four small
        ones while the main marker is not wholly in the image.

        One or two small ones far away (14 px at 1 m) may come with others the fast pass
        missed, and so few rarely give a pose good to 1 cm. Below 0.3 m, where the main
        marker no longer fits a 640x360 image, the ring markers are 55-70 px and the fast
        pass finds them. Where the small ones place the main marker inside the image (a
        homography of the pad plane), it should have been found: the full pass looks.
        """
        assert self.pad is not None
        if self.pad.main.marker_id in found:
            return True
        small = [(k, q) for k, q in found.items() if self.pad.marker(k) is not None]
        if len(small) < 4:
            return False
        src = []
        for k, _ in small:
            pm = self.pad.marker(k)
            assert pm is not None
            src.append(marker_object_points(pm.size_m, pm.center_xy_m)[:, :2])
        dst = np.vstack([q for _, q in small])
        hom, _ = cv2.findHomography(np.vstack(src), dst)
        if hom is None:
            return False
        main = self.pad.main
        outline = marker_object_points(main.size_m, main.center_xy_m)[:, :2].reshape(-1, 1, 2)
        px = cv2.perspectiveTransform(outline, hom).reshape(-1, 2)
        h, w = shape[:2]
        inside = bool(np.all((px >= 2) & (px <= np.array([w - 3, h - 3]))))
        return not inside

    def _subpix(self, gray: NDArray[np.uint8], quad: FloatArray) -> FloatArray:
        # What ArUco's CORNER_REFINE_SUBPIX does: cornerSubPix with a window of at most
        # corner_refinement_win_px, and at most 0.3 of a cell (OpenCV's relative size).
        cell_px = polygon_size_px(quad) / self._cells
        win = int(min(self.corner_refinement_win_px, max(1, round(0.3 * cell_px))))
        pts = np.ascontiguousarray(quad, dtype=np.float32).reshape(4, 1, 2)
        out = cv2.cornerSubPix(gray, pts, (win, win), (-1, -1), self._subpix_criteria)
        return np.asarray(out, dtype=np.float64).reshape(4, 2)

    def detect(
        self, image: NDArray[np.uint8], *, attitude_rad: tuple[float, float] | None = None
    ) -> list[MarkerObservation]:
        """Markers in ``image`` (grayscale or BGR) with the camera pose over each.

        ``attitude_rad = (roll, pitch)`` of the camera (see
        :func:`ardrone_autoland.geometry.camera_tilt_from_navdata`) fixes the tilt; then
        only position and yaw are solved. With a pad configured, one observation for the
        whole pad is returned (``marker_id`` = the main marker's id).
        """
        self._frame += 1
        camera = self._camera_for(image)
        found = self._corners(image, camera, pad_only=self.pad is not None, window=True)
        if self.pad is not None:
            obs = self._detect_pad(found, camera, image.shape, attitude_rad)
            return [] if obs is None else [obs]
        out: list[MarkerObservation] = []
        for marker_id, corners in found:
            if self.marker_id is not None and marker_id != self.marker_id:
                continue
            obj = marker_object_points(self.marker_size_m)
            pose, choice = self._solve(marker_id, obj, corners, camera, attitude_rad)
            if pose is None:
                continue
            bound = self._position_error_m(obj, corners, camera, pose, attitude_rad)
            obs = self._observation(
                marker_id,
                corners,
                pose,
                camera,
                image.shape,
                attitude_rad,
                (marker_id,),
                position_error_m=bound,
                choice=choice,
                tilt_residual_rad=self._tilt_residual(obj, corners, camera, pose, attitude_rad),
            )
            if obs is not None:
                out.append(obs)
        return out

    def _solve(
        self,
        key: int,
        obj: FloatArray,
        corners: FloatArray,
        camera: CameraModel,
        attitude_rad: tuple[float, float] | None,
    ) -> tuple[CameraPose | None, PoseChoice | None]:
        if self.method == "epnp":
            return solve_epnp(obj, corners, camera), None
        if attitude_rad is not None:
            pose = solve_with_attitude(obj, corners, camera, attitude_rad[0], attitude_rad[1])
            self._remember(key, None, pose)
            return pose, None
        choice = resolve_pose(
            solve_ippe_square(corners, camera, self.marker_size_m),
            previous_r_world_cam=self._prior(key),
            clear_ratio=self.ambiguity_ratio,
        )
        pose = None if choice is None else choice.pose
        self._remember(key, choice, pose)
        return pose, choice

    def _observation(
        self,
        marker_id: int,
        corners: FloatArray,
        pose: CameraPose,
        camera: CameraModel,
        shape: tuple[int, ...],
        attitude_rad: tuple[float, float] | None,
        ids: tuple[int, ...],
        size_px: float | None = None,
        position_error_m: float = math.nan,
        choice: PoseChoice | None = None,
        tilt_residual_rad: tuple[float, float] | None = None,
    ) -> MarkerObservation | None:
        err = pose.reprojection_error_px
        if not math.isfinite(err) or err > self.reject_reprojection_error_px:
            log.debug("marker_pose_rejected", marker_id=marker_id, reprojection_error_px=err)
            return None
        size = polygon_size_px(corners) if size_px is None else size_px
        yaw, roll, pitch = pose.angles_rad
        if attitude_rad is not None:
            roll, pitch = attitude_rad  # exactly what was imposed, not the round trip
        h, w = shape[:2]
        margin = float(
            np.min(
                np.concatenate(
                    [corners[:, 0], corners[:, 1], w - 1 - corners[:, 0], h - 1 - corners[:, 1]]
                )
            )
        )
        # Quality: small markers, large residuals and corners hugging the border all make
        # the pose less trustworthy; each factor is 1 for a good view.
        quality = (
            min(1.0, size / (3.0 * self.min_size_px))
            * math.exp(-((err / self.max_reprojection_error_px) ** 2) / 2.0)
            * min(1.0, max(0.0, margin) / 10.0 + 0.5)
        )
        reliable = err <= self.max_reprojection_error_px and size >= self.min_size_px
        c = pose.position_m
        alt = choice.alternative if choice is not None and choice.ambiguous else None
        if alt is not None:
            # Never at full weight: either solution may be the right one.
            reliable = False
            quality *= 0.25
            gap = float(np.linalg.norm(alt.position_m - c))
            position_error_m = (
                max(position_error_m, gap) if math.isfinite(position_error_m) else gap
            )
        obs = MarkerObservation(
            marker_id=marker_id,
            corners_px=corners,
            camera_position_m=(float(c[0]), float(c[1]), float(c[2])),
            yaw_rad=float(yaw),
            roll_rad=float(roll),
            pitch_rad=float(pitch),
            reprojection_error_px=float(err),
            size_px=float(size),
            quality=float(min(1.0, quality)),
            reliable=bool(reliable),
            r_world_cam=pose.r_world_cam,
            marker_ids=ids,
            attitude_fixed=attitude_rad is not None and self.method != "epnp",
            position_error_m=float(position_error_m),
            tilt_residual_rad=tilt_residual_rad,
        )
        if alt is None:
            return obs
        a = alt.position_m
        return dataclasses.replace(
            obs,
            ambiguous=True,
            alternative_position_m=(float(a[0]), float(a[1]), float(a[2])),
            alternative_yaw_rad=float(alt.angles_rad[0]),
            alternative_reprojection_error_px=float(alt.reprojection_error_px),
            alternative_r_world_cam=alt.r_world_cam,
        )

    def _detect_pad(
        self,
        found: Sequence[tuple[int, FloatArray]],
        camera: CameraModel,
        shape: tuple[int, ...],
        attitude_rad: tuple[float, float] | None,
        *,
        retry: bool = True,
    ) -> MarkerObservation | None:
        assert self.pad is not None
        objs: list[FloatArray] = []
        imgs: list[FloatArray] = []
        ids: list[int] = []
        for marker_id, corners in found:
            pm = self.pad.marker(marker_id)
            if pm is None or marker_id in ids:
                continue
            objs.append(marker_object_points(pm.size_m, pm.center_xy_m))
            imgs.append(corners)
            ids.append(marker_id)
        if not ids:
            return None
        sizes = [polygon_size_px(c) for c in imgs]
        keep = [i for i, u in enumerate(self._pad_keep(ids, sizes)) if u]
        objs = [objs[i] for i in keep]
        imgs = [imgs[i] for i in keep]
        ids = [ids[i] for i in keep]
        obj_all = np.vstack(objs)
        img_all = np.vstack(imgs)
        main_key = self.pad.main.marker_id
        pose: CameraPose | None
        choice: PoseChoice | None = None
        if self.method == "epnp":
            pose = solve_epnp(obj_all, img_all, camera)
        elif attitude_rad is not None:
            pose = solve_with_attitude(obj_all, img_all, camera, attitude_rad[0], attitude_rad[1])
            self._remember(main_key, None, pose)
        else:
            # The largest marker's two closed-form IPPE poses (moved to the pad frame: its
            # axes are the pad's) each seed a joint refinement on every marker kept.
            i = int(np.argmax([polygon_size_px(c) for c in imgs]))
            pm = self.pad.marker(ids[i])
            assert pm is not None
            shift = np.array([pm.center_xy_m[0], pm.center_xy_m[1], 0.0])
            seeds = [
                CameraPose(p.r_world_cam, p.position_m + shift, p.reprojection_error_px)
                for p in solve_ippe_square(imgs[i], camera, pm.size_m, refine=False)
            ]
            joint = sorted(
                (refine_pose(obj_all, img_all, camera, p) for p in seeds),
                key=lambda p: p.reprojection_error_px,
            )
            choice = resolve_pose(
                joint, previous_r_world_cam=self._prior(main_key), clear_ratio=self.ambiguity_ratio
            )
            pose = None if choice is None else choice.pose
            self._remember(main_key, choice, pose)
        if pose is None:
            return None
        # A marker that disagrees with the pad's pose (a misread quad, a marker moved on
        # the pad) is dropped and the pose solved again without it.
        resid = (
            project_points(obj_all, camera, pose.r_world_cam, pose.position_m) - img_all
        ).reshape(-1, 4, 2)
        per_marker = np.sqrt(np.mean(np.sum(resid * resid, axis=2), axis=1))
        bad = per_marker > self.reject_reprojection_error_px
        if bad.any():
            if not retry or bad.all():
                return None
            good = {ids[j] for j in range(len(ids)) if not bad[j]}
            again = [(k, c) for k, c in found if k in good]
            return self._detect_pad(again, camera, shape, attitude_rad, retry=False)
        main = self.pad.main
        main_obj = marker_object_points(main.size_m, main.center_xy_m)
        main_px = project_points(main_obj, camera, pose.r_world_cam, pose.position_m)
        err = reprojection_error_px(obj_all, img_all, camera, pose.r_world_cam, pose.position_m)
        pose = CameraPose(pose.r_world_cam, pose.position_m, err)
        bound = self._position_error_m(obj_all, img_all, camera, pose, attitude_rad)
        if main.marker_id not in ids and not bound <= self.pad_accuracy_m:
            # Small markers alone far away: a 2 cm marker is 14 px at 1 m, where its height
            # is off by 1.5-2 cm with the attitude and its position by 10-30 cm without
            # (rendered views); fused, such a fix jumps the estimate. The bound follows
            # from the corners' pixel spread, so the same rule keeps the ring at 0.2-0.25 m
            # (markers of 55-70 px, bound under 1 cm) and the nested marker below that.
            log.debug(
                "pad_pose_too_uncertain",
                marker_ids=ids,
                position_error_m=bound,
                size_px=max(sizes),
            )
            return None
        # Size: the largest marker seen, since that limits the corner precision.
        size_px = max(polygon_size_px(c) for c in imgs)
        return self._observation(
            main.marker_id,
            main_px,
            pose,
            camera,
            shape,
            attitude_rad,
            tuple(ids),
            size_px,
            position_error_m=bound,
            choice=choice,
            tilt_residual_rad=self._tilt_residual(obj_all, img_all, camera, pose, attitude_rad),
        )

    def _pad_keep(self, ids: Sequence[int], sizes: Sequence[float]) -> list[bool]:
        """Which of a pad's markers the pose uses."""
        assert self.pad is not None
        if not ids:
            return []
        if self.pad.main.marker_id not in ids:
            # Without the main marker, the small ones' spread is what fixes the scale and
            # the tilt: at 1 m four 14 px markers give the height to 1 mm with the
            # attitude, the largest alone to 1.5-2 cm (rendered views, main marker hidden).
            return [True] * len(ids)
        # Far away, the small markers' corners are a few pixels apart and only add noise
        # (measured: 1 m over the default pad, 0.5 mm worse with them): use markers of at
        # least 1.5 x min_size_px, or the largest one if none is that big.
        big_enough = 1.5 * self.min_size_px
        return [sz >= big_enough or sz == max(sizes) for sz in sizes]

    def _tilt_residual(
        self,
        obj: FloatArray,
        img: FloatArray,
        camera: CameraModel,
        pose: CameraPose,
        attitude_rad: tuple[float, float] | None,
    ) -> tuple[float, float] | None:
        """The free pose's (roll, pitch) less the fixed attitude (None: none was fixed).

        Refined from the fixed pose, the free pose is the local minimum next to it, so the
        planar ambiguity's far solution is not in play."""
        if attitude_rad is None or self.method == "epnp":
            return None
        roll, pitch = free_tilt_rad(obj, img, camera, pose)
        return (
            math.remainder(roll - attitude_rad[0], math.tau),
            math.remainder(pitch - attitude_rad[1], math.tau),
        )

    def _position_error_m(
        self,
        obj: FloatArray,
        img: FloatArray,
        camera: CameraModel,
        pose: CameraPose,
        attitude_rad: tuple[float, float] | None,
    ) -> float:
        """Three standard deviations of the position from these corners (groups of four,
        one per marker): each marker's corner noise from its pixel size
        (:meth:`corner_noise_for_px`), or what the fit's residuals show if that is more."""
        err = pose.reprojection_error_px
        if not math.isfinite(err):
            return math.inf
        quads = np.asarray(img, dtype=np.float64).reshape(-1, 4, 2)
        noise = [max(self.corner_noise_for_px(polygon_size_px(q)), err) for q in quads]
        fixed = attitude_rad is not None and self.method != "epnp"
        sigma = position_sigma_m(
            obj,
            camera,
            pose.r_world_cam,
            pose.position_m,
            np.repeat(noise, 4),
            attitude_fixed=fixed,
        )
        return 3.0 * sigma
