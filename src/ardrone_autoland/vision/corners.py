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


# Why an edge refinement gives up (the caller then keeps cornerSubPix corners); counted
# by the detector, reported by the benchmark.
FAIL_SHORT = "side_too_short"
FAIL_BORDER = "edge_at_image_border"
FAIL_CONTRAST = "too_few_edge_points"
FAIL_MOVED = "moved_too_far"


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
    quads = np.asarray(corners_px, dtype=np.float64).reshape(1, 4, 2)
    out, why = refine_quads_from_edges(gray, quads, camera, cells=cells, min_contrast=min_contrast)
    return None if why[0] else out[0]


def refine_quads_from_edges(
    gray: NDArray[np.uint8],
    quads_px: FloatArray,
    camera: CameraModel,
    *,
    cells: int = 7,
    min_contrast: float = 20.0,
) -> tuple[FloatArray, list[str]]:
    """:func:`refine_corners_from_edges` for N quads (Nx4x2) at once.

    Returns the refined quads (Nx4x2; a failed one keeps its input corners) and, per quad,
    ``""`` or why it failed (``FAIL_*``). Every side of every quad is sampled in one
    ``remap`` and fitted with array operations: a pad's 17 markers cost about what one
    costs, where a Python loop per side cost ~1 ms per marker.
    """
    c = np.asarray(quads_px, dtype=np.float64).reshape(-1, 4, 2)
    nq = c.shape[0]
    why = [""] * nq
    if nq == 0:
        return c.copy(), why
    h, w = gray.shape[:2]
    nxt, prev = [1, 2, 3, 0], [3, 0, 1, 2]
    sides = c[:, nxt] - c  # side i runs from corner i to corner i+1
    lengths = np.hypot(sides[..., 0], sides[..., 1])  # (N, 4)
    min_len = lengths.min(axis=1)
    short = min_len < 8.0
    dirs = sides / np.maximum(lengths, 1e-9)[..., None]
    nrms = np.stack([-dirs[..., 1], dirs[..., 0]], axis=-1)
    mids = c + sides / 2
    outward = np.sum(nrms * (mids - c.mean(axis=1, keepdims=True)), axis=-1) >= 0
    nrms = np.where(outward[..., None], nrms, -nrms)  # towards the quiet zone
    # Per quad, the same profile and sample count on its four sides as before batching:
    # a profile of +-reach (a third of a cell, 1.5..4 px) in 0.25 px steps, and
    # min side / 2 (6..48) samples along each side; shorter ones are padded and masked.
    step = 0.25
    reach = np.clip(0.3 * min_len / cells, 1.5, 4.0)  # (N,)
    n_off = np.floor(2.0 * reach / step + 1e-9 / step).astype(np.int64) + 1
    n_s = np.clip(min_len / 2.0, 6, 48).astype(np.int64)
    omax, smax = int(n_off.max()), int(n_s.max())
    col = np.arange(omax)
    in_reach = col[None, :] < n_off[:, None]  # (N, omax)
    offsets = np.where(in_reach, -reach[:, None] + step * col[None, :], 0.0)
    idx = np.arange(smax)
    s = 0.12 + 0.76 * idx[None, :] / np.maximum(n_s[:, None] - 1, 1)  # (N, smax)
    s_ok = idx[None, :] < n_s[:, None]
    s = np.where(s_ok, s, 0.5)
    base = c[:, :, None, :] + s[:, None, :, None] * sides[:, :, None, :]  # (N, 4, smax, 2)
    # An edge at the image border has its profile cut. The samples of a side span a
    # parallelogram (along the side, across it): its four vertices bound them all.
    s_last = s[np.arange(nq), n_s - 1]
    along = np.stack([np.full(nq, 0.12), s_last], axis=1)  # (N, 2)
    across = np.stack([-reach, -reach + step * (n_off - 1)], axis=1)  # (N, 2)
    ends = (
        c[:, :, None, None, :]
        + along[:, None, :, None, None] * sides[:, :, None, None, :]
        + across[:, None, None, :, None] * nrms[:, :, None, None, :]
    ).reshape(nq, -1, 2)
    border = (
        (ends[..., 0].min(axis=1) < 0)
        | (ends[..., 1].min(axis=1) < 0)
        | (ends[..., 0].max(axis=1) > w - 1)
        | (ends[..., 1].max(axis=1) > h - 1)
    )
    # Only the part of the image under the samples is converted to float.
    x0 = int(np.clip(np.floor(ends[..., 0].min()) - 1, 0, w - 1))
    y0 = int(np.clip(np.floor(ends[..., 1].min()) - 1, 0, h - 1))
    x1 = int(np.clip(np.ceil(ends[..., 0].max()) + 2, x0 + 1, w))
    y1 = int(np.clip(np.ceil(ends[..., 1].max()) + 2, y0 + 1, h))
    # The sample grid (N, 4, smax, omax) in float32, relative to the ROI: the big arrays
    # of this function are this, the profiles and their cumulative sums.
    off32 = offsets.astype(np.float32)[:, None, None, :]
    base32 = (base - np.array([x0, y0], dtype=np.float64)).astype(np.float32)
    nrm32 = nrms.astype(np.float32)
    mx = base32[..., 0, None] + off32 * nrm32[:, :, None, None, 0]
    my = base32[..., 1, None] + off32 * nrm32[:, :, None, None, 1]
    roi = np.asarray(gray[y0:y1, x0:x1], dtype=np.float32)
    prof = np.asarray(
        cv2.remap(
            roi, mx.reshape(nq * 4 * smax, -1), my.reshape(nq * 4 * smax, -1), cv2.INTER_LINEAR
        ),
        dtype=np.float32,
    ).reshape(nq, 4, smax, -1)
    # Dark and light levels: the mean of the first and last sixth of each quad's profile;
    # columns past a quad's own profile length are never summed. Every sum needed (all
    # columns, the first and last sixth, the two end columns) is one batched product.
    k = np.maximum(1, n_off // 6)
    nk, nn = k[:, None], n_off[:, None]
    pick = np.stack(
        [col < nn, col < nk, (col >= nn - nk) & (col < nn), (col == 0) & (nn > 0), col == nn - 1],
        axis=-1,
    ).astype(np.float32)  # (N, omax, 5)
    # einsum, not @: numpy hands @ to a multi-threaded BLAS, slower for these sizes.
    sums = np.einsum("nso,nok->nsk", prof.reshape(nq, 4 * smax, -1), pick)
    sums = np.asarray(sums, np.float64).reshape(nq, 4, smax, 5)
    kq = k[:, None, None].astype(np.float64)
    total = sums[..., 0]
    dark = sums[..., 1] / kq
    light = sums[..., 2] / kq
    contrast = light - dark
    ok = (contrast > min_contrast) & s_ok[:, None, :]
    scale = 1.0 / np.where(ok, contrast, 1.0)
    # Edge position by the area method: for a monotone step of any symmetric blur (and for
    # a pixel-area-sampled step under linear interpolation) the edge sits at ``t_end -
    # integral of the normalised profile`` (trapezoid rule). Unlike a half-level crossing
    # it has no bias depending on where the edge falls between pixel centres.
    first = (sums[..., 3] - dark) * scale
    last = (sums[..., 4] - dark) * scale
    n_q = n_off[:, None, None].astype(np.float64)
    area = ((total - n_q * dark) * scale - 0.5 * (first + last)) * step
    t_end = (-reach + step * (n_off - 1))[:, None, None]
    t = t_end - area  # (N, 4, smax)
    reach = reach[:, None, None]
    good = ok & (np.abs(t) < reach)
    n_good = good.sum(axis=2)  # (N, 4)
    few = (n_good < np.maximum(4, n_s // 3)[:, None]).any(axis=1)
    edge = base + t[..., None] * nrms[:, :, None, :]
    e = _undistort_px(edge.reshape(-1, 2), camera).reshape(edge.shape)
    wgt = good.astype(np.float64)
    mean, d = _fit_lines(e, wgt)
    # One robust pass: drop points far off the line (a nick, a specular glint).
    nrm_line = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    resid = np.sum((e - mean[:, :, None, :]) * nrm_line[:, :, None, :], axis=-1)
    cnt = np.maximum(wgt.sum(axis=2), 1.0)
    mu = (resid * wgt).sum(axis=2) / cnt
    sd = np.sqrt(np.maximum(((resid - mu[..., None]) ** 2 * wgt).sum(axis=2) / cnt, 0.0))
    keep = (np.abs(resid) < np.maximum(0.3, 3.0 * sd)[..., None]) & good
    refit = keep.sum(axis=2) >= 4
    wgt2 = np.where(refit[..., None], keep.astype(np.float64), wgt)
    mean, d = _fit_lines(e, wgt2)
    # Corner i is where side i-1 (ending at it) meets side i (starting at it).
    p1, d1 = mean[:, prev], d[:, prev]
    p2, d2 = mean, d
    det = d1[..., 0] * (-d2[..., 1]) - (-d2[..., 0]) * d1[..., 1]
    parallel = np.asarray((np.abs(det) < 1e-6).any(axis=1), dtype=bool)
    rhs = p2 - p1
    t1 = (rhs[..., 0] * (-d2[..., 1]) - (-d2[..., 0]) * rhs[..., 1]) / np.where(
        np.abs(det) < 1e-6, 1.0, det
    )
    out = p1 + t1[..., None] * d1
    out = _distort_px(out.reshape(-1, 2), camera).reshape(nq, 4, 2)
    # A refinement that moves a corner by more than a third of a cell went wrong.
    moved = np.max(np.linalg.norm(out - c, axis=2), axis=1)
    side = np.mean(lengths, axis=1)
    too_far = ~(moved <= np.maximum(1.5, 0.35 * side / cells))
    result = c.copy()
    for q in range(nq):
        if short[q]:
            why[q] = FAIL_SHORT
        elif border[q]:
            why[q] = FAIL_BORDER
        elif few[q] or parallel[q]:
            why[q] = FAIL_CONTRAST
        elif too_far[q]:
            why[q] = FAIL_MOVED
        else:
            result[q] = out[q]
    return result, why


def _fit_lines(points: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted total least squares per side: centroids and principal directions.

    ``points`` (N, 4, S, 2), ``weights`` (N, 4, S) of 0/1; the 2x2 eigenproblem in closed
    form."""
    wsum = np.maximum(weights.sum(axis=2), 1e-12)
    mean = (points * weights[..., None]).sum(axis=2) / wsum[..., None]
    dlt = (points - mean[:, :, None, :]) * np.sqrt(weights)[..., None]
    sxx = np.sum(dlt[..., 0] ** 2, axis=2)
    syy = np.sum(dlt[..., 1] ** 2, axis=2)
    sxy = np.sum(dlt[..., 0] * dlt[..., 1], axis=2)
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return mean, np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _side(c: FloatArray) -> float:
    return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
