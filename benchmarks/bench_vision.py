"""Vision accuracy and speed: `python benchmarks/bench_vision.py [--renderer sim|own]`.

A script, not a test. It reproduces the paper's two test benches (Shoaran & Fattahi Sani,
13 cm ARUCO_ORIGINAL marker, 640x360 bottom camera fx 687.6) on rendered images:

* height sweep 0.3 .. 1.6 m over the marker centre (paper: up to 11.2 cm height error),
* lateral sweep 0 .. 0.28 m at 0.78 m height (paper: up to 1.8 cm lateral error),

each for EPnP (the paper's solver), IPPE_SQUARE alone and IPPE_SQUARE with the attitude
given, plus rows that show what the corner refinement buys; then random poses (0.5 to
1.6 m, any yaw, a few degrees of tilt, marker fully in view) with percentiles, images
without a marker, and detection + pose time per frame beside plain
``ArucoDetector.detectMarkers`` on the same frames (one OpenCV thread).

Images come from the fake drone's renderer (``sim/render.py``: supersampled, sensor noise,
exposure blur of a slowly drifting drone) and go through an H.264 round trip with the fake
drone's encoder (libx264 zero-latency, GOP 15, as the 2.0 firmware), decoded with PyAV.
``--renderer own`` uses ``vision/synthetic.py`` instead (Gaussian blur, noise, libx264).
Timing figures are medians over ``--repeats`` runs; the machine may be shared and noisy.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.geometry import camera_rotation_world, wrap_angle
from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector
from ardrone_autoland.vision.pose import (
    CameraPose,
    choose_pose,
    marker_object_points,
    project_points,
    solve_epnp,
    solve_ippe_square,
    solve_with_attitude,
)

CAM = CameraModel.ardrone2_bottom()
SIZE_M = 0.13
MARKER_ID = 7
Image = NDArray[np.uint8]


# ----------------------------------------------------------------------------- images


class H264RoundTrip:
    """The fake drone's encoder, decoded back with PyAV (what the client would see)."""

    def __init__(self) -> None:
        import av

        from ardrone_autoland.h264 import H264Encoder

        self._enc = H264Encoder(CAM.width_px, CAM.height_px, 30, 15)
        self._dec = av.CodecContext.create("h264", "r")
        self._av = av

    def __call__(self, bgr: Image) -> Image:
        out: Image | None = None
        for payload, _is_idr in self._enc.encode(bgr):
            for frame in self._dec.decode(self._av.Packet(payload)):
                out = np.asarray(frame.to_ndarray(format="bgr24"), np.uint8)
        if out is None:
            raise RuntimeError("the encoder held a frame back")
        return out


class Source:
    """Renders a view of the marker (or of the bare floor) and compresses it."""

    def __init__(self, renderer: str, seed: int) -> None:
        self.kind = renderer
        self.rng = np.random.default_rng(seed)
        if renderer == "sim":
            from ardrone_autoland.sim.render import MarkerSpec, RenderEffects, Renderer, Scene

            self._effects = RenderEffects(exposure_s=0.008, noise_std=2.0)
            self._r = Renderer(CAM, Scene(markers=(MarkerSpec(marker_id=MARKER_ID),)))
            self._empty = Renderer(CAM, Scene(markers=(), floor_seed=seed + 1))
            self._h264: Callable[[Image], Image] = H264RoundTrip()
        else:
            from ardrone_autoland.vision.synthetic import RenderEffects as OwnEffects
            from ardrone_autoland.vision.synthetic import SyntheticCamera

            self._own_fx: Any = OwnEffects(blur_sigma_px=0.6, noise_sigma=2.0, h264=True)
            self._s = SyntheticCamera(CAM, marker_id=MARKER_ID, seed=seed)

    def pad_views(self, n: int, rng: np.random.Generator) -> list[Image]:
        """Views of the default landing pad (0.3-1.2 m, any yaw), through the same H.264."""
        from ardrone_autoland.sim.render import Renderer
        from ardrone_autoland.sim.scenario import Scenario

        scenario = Scenario(marker_id=MARKER_ID, landing_pad=True)
        renderer = Renderer(CAM, scenario.scene())
        h264 = H264RoundTrip()
        out = []
        for _ in range(n):
            z = rng.uniform(0.3, 1.2)
            r = camera_rotation_world(rng.uniform(-math.pi, math.pi))
            pos = (rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03), z)
            out.append(h264(renderer.render(pos, r, effects=scenario.effects, rng=rng)))
        return out

    def view(
        self, pos: tuple[float, float, float], r: NDArray[np.float64], *, marker: bool = True
    ) -> Image:
        if self.kind == "sim":
            # A hovering drone drifts a few cm/s: that, over an 8 ms exposure, is the blur.
            v = self.rng.normal(0.0, 0.05, 3)
            rend = self._r if marker else self._empty
            img = rend.render(pos, r, effects=self._effects, velocity_m_s=tuple(v), rng=self.rng)
            return self._h264(img)
        return self._s.render(r, pos, effects=self._own_fx, rng=self.rng, with_marker=marker)


# --------------------------------------------------------------------------- solvers

Solver = Callable[[NDArray[np.float64], tuple[float, float]], CameraPose | None]


def _epnp(c: NDArray[np.float64], _att: tuple[float, float]) -> CameraPose | None:
    return solve_epnp(marker_object_points(SIZE_M), c, CAM)


def _ippe(c: NDArray[np.float64], _att: tuple[float, float]) -> CameraPose | None:
    # No previous pose: every frame is solved cold, the worst case for the ambiguity.
    return choose_pose(solve_ippe_square(c, CAM, SIZE_M))


def _ippe_att(c: NDArray[np.float64], att: tuple[float, float]) -> CameraPose | None:
    return solve_with_attitude(marker_object_points(SIZE_M), c, CAM, att[0], att[1])


@dataclass
class Method:
    name: str
    detector: MarkerDetector
    solve: Solver
    imu_noise_deg: float = 0.0


def methods() -> list[Method]:
    edges = MarkerDetector(CAM, marker_id=MARKER_ID)
    subpix = MarkerDetector(CAM, marker_id=MARKER_ID, corner_refinement="subpix")
    none = MarkerDetector(CAM, marker_id=MARKER_ID, corner_refinement="none")
    return [
        Method("EPnP (paper), cornerSubPix corners", subpix, _epnp),
        Method("EPnP, edge-refined corners", edges, _epnp),
        Method("IPPE_SQUARE, OpenCV default corners (none)", none, _ippe),
        Method("IPPE_SQUARE, cornerSubPix corners", subpix, _ippe),
        Method("IPPE_SQUARE (edge-refined corners)", edges, _ippe),
        Method("IPPE_SQUARE + attitude", edges, _ippe_att),
        Method("IPPE_SQUARE + attitude, 0.2 deg IMU error", edges, _ippe_att, 0.2),
    ]


def corners_of(det: MarkerDetector, img: Image) -> NDArray[np.float64] | None:
    for marker_id, c in det.detect_corners(img):
        if marker_id == MARKER_ID:
            return c
    return None


# ---------------------------------------------------------------------------- sweeps


SweepRow = tuple[float, float, int, int, tuple[float, float, float]]


def sweep(
    src: Source,
    poses: list[tuple[float, float, float]],
    frames: int,
    axis: Callable[[NDArray[np.float64], tuple[float, float, float]], float],
    rng: np.random.Generator,
) -> dict[str, SweepRow]:
    """Per method: (max error, RMS error, frames solved, frames, pose of the max)."""
    ms = methods()
    errs: dict[str, list[float]] = {m.name: [] for m in ms}
    where: dict[str, list[tuple[float, float, float]]] = {m.name: [] for m in ms}
    missed: dict[str, int] = {m.name: 0 for m in ms}
    r = camera_rotation_world(0.0)
    total = 0
    for pos in poses:
        for _ in range(frames):
            img = src.view(pos, r)
            total += 1
            cache: dict[int, NDArray[np.float64] | None] = {}
            for m in ms:
                key = id(m.detector)
                if key not in cache:
                    cache[key] = corners_of(m.detector, img)
                c = cache[key]
                noise = np.radians(m.imu_noise_deg)
                att = (
                    (float(rng.normal(0, noise)), float(rng.normal(0, noise)))
                    if noise
                    else (0.0, 0.0)
                )
                pose = None if c is None else m.solve(c, att)
                if pose is None:
                    missed[m.name] += 1
                    continue
                errs[m.name].append(axis(pose.position_m, pos))
                where[m.name].append(pos)
    out = {}
    for m in ms:
        e = np.abs(np.asarray(errs[m.name])) if errs[m.name] else np.array([math.inf])
        at = where[m.name][int(np.argmax(e))] if errs[m.name] else (math.nan,) * 3
        out[m.name] = (float(e.max()), float(np.sqrt(np.mean(e * e))), len(errs[m.name]), total, at)
    return out


def _cm(v: float) -> str:
    return f"{100 * v:8.2f}" if v < 10 else f"{100 * v:8.1e}"


def print_sweep(title: str, paper_cm: float, res: dict[str, SweepRow], at_index: int) -> None:
    print(f"\n{title}  (paper: max {paper_cm} cm)")
    print(f"| {'method':<44} |   max cm |   RMS cm | max at | solved |")
    print(f"|{'-' * 46}|---------:|---------:|-------:|-------:|")
    for name, (mx, rms, n, total, at) in res.items():
        print(
            f"| {name:<44} | {_cm(mx)} | {_cm(rms)} | {at[at_index]:4.2f} m | {n:3d}/{total:<3d}|"
        )


def in_view(pos: NDArray[np.float64], r: NDArray[np.float64], margin_px: float) -> bool:
    # The marker and its white quiet zone (one cell) fully in the image.
    px = project_points(marker_object_points(SIZE_M * 9 / 7), CAM, r, pos)
    return bool(
        np.all(px[:, 0] > margin_px)
        and np.all(px[:, 0] < CAM.width_px - 1 - margin_px)
        and np.all(px[:, 1] > margin_px)
        and np.all(px[:, 1] < CAM.height_px - 1 - margin_px)
    )


def random_poses(src: Source, n: int, n_empty: int, rng: np.random.Generator) -> None:
    det = MarkerDetector(CAM, marker_id=None)
    res: dict[str, list[float]] = {
        k: [] for k in ("pos_free", "yaw_free", "pos_att", "yaw_att", "z_free", "z_att")
    }
    detected = wrong_id = unreliable = ambiguous = 0
    for _ in range(n):
        while True:
            z = rng.uniform(0.5, 1.6)
            yaw = rng.uniform(-math.pi, math.pi)
            roll, pitch = np.radians(np.clip(rng.normal(0.0, 2.5, 2), -6.0, 6.0))
            half = 0.45 * z
            pos = np.array([rng.uniform(-half, half), rng.uniform(-half * 0.6, half * 0.6), z])
            r = camera_rotation_world(yaw, roll, pitch)
            if in_view(pos, r, 3.0):
                break
        img = src.view((float(pos[0]), float(pos[1]), float(pos[2])), r)
        det.reset()
        found = det.detect(img)
        fixed = det.detect(img, attitude_rad=(float(roll), float(pitch)))
        if not found or not fixed:
            continue
        detected += 1
        if any(o.marker_id != MARKER_ID for o in found):
            wrong_id += 1
        o, f = found[0], fixed[0]
        unreliable += not f.reliable
        ambiguous += o.ambiguous
        res["pos_free"].append(float(np.linalg.norm(np.subtract(o.camera_position_m, pos))))
        res["pos_att"].append(float(np.linalg.norm(np.subtract(f.camera_position_m, pos))))
        res["z_free"].append(abs(o.camera_position_m[2] - pos[2]))
        res["z_att"].append(abs(f.camera_position_m[2] - pos[2]))
        res["yaw_free"].append(abs(math.degrees(wrap_angle(o.yaw_rad - yaw))))
        res["yaw_att"].append(abs(math.degrees(wrap_angle(f.yaw_rad - yaw))))
    false_pos = 0
    for _ in range(n_empty):
        # The same floor and effects, no marker in the scene.
        floor_pos = (rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.uniform(0.3, 2.0))
        r = camera_rotation_world(rng.uniform(-math.pi, math.pi))
        false_pos += len(det.detect(src.view(floor_pos, r, marker=False)))
    print(
        f"\nrandom poses: {n} views, z 0.5-1.6 m, any yaw, tilt sigma 2.5 deg (max 6), "
        f"marker fully in view"
    )
    print(
        f"detected {detected}/{n}, wrong id {wrong_id}, flagged unreliable {unreliable} "
        f"(attitude given); without a prior, reported ambiguous {ambiguous}; "
        f"detections in {n_empty} images without a marker: {false_pos}"
    )
    print(f"| {'error':<32} |    p50 |    p95 |    p99 |    max |")
    print(f"|{'-' * 34}|-------:|-------:|-------:|-------:|")
    for key, label, scale in (
        ("pos_free", "position, IPPE_SQUARE (cm)", 100),
        ("pos_att", "position, + attitude (cm)", 100),
        ("z_free", "height, IPPE_SQUARE (cm)", 100),
        ("z_att", "height, + attitude (cm)", 100),
        ("yaw_free", "yaw, IPPE_SQUARE (deg)", 1),
        ("yaw_att", "yaw, + attitude (deg)", 1),
    ):
        v = np.asarray(res[key]) * scale
        if v.size == 0:
            continue
        p50, p95, p99 = np.percentile(v, (50, 95, 99))
        print(f"| {label:<32} | {p50:6.3f} | {p95:6.3f} | {p99:6.3f} | {v.max():6.3f} |")


# ---------------------------------------------------------------------------- timing


def timing(src: Source, repeats: int, frames: int, rng: np.random.Generator) -> None:
    cv2.setNumThreads(1)
    images = []
    for _ in range(frames):
        z = rng.uniform(0.5, 1.6)
        r = camera_rotation_world(rng.uniform(-math.pi, math.pi))
        images.append(src.view((rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), z), r))
    grays = [cv2.cvtColor(i, cv2.COLOR_BGR2GRAY) for i in images]
    pad_images = src.pad_views(frames, rng)
    pad_grays = [cv2.cvtColor(i, cv2.COLOR_BGR2GRAY) for i in pad_images]
    plain = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_ORIGINAL),
        cv2.aruco.DetectorParameters(),
    )
    det = MarkerDetector(CAM)
    subpix = MarkerDetector(CAM, corner_refinement="subpix")
    full = MarkerDetector(CAM, fast_threshold_window_px=0)
    pad = MarkerDetector(CAM, pad=LandingPad.default())

    def once(fn: Callable[[int], object]) -> float:
        start = time.perf_counter()
        for i in range(frames):
            fn(i)
        return (time.perf_counter() - start) / frames

    pipelines: list[tuple[str, Callable[[int], object]]] = [
        ("plain ArucoDetector.detectMarkers (gray)", lambda i: plain.detectMarkers(grays[i])),
        ("MarkerDetector.detect, cornerSubPix only", lambda i: subpix.detect(images[i])),
        ("MarkerDetector.detect (BGR in)", lambda i: det.detect(images[i])),
        (
            "MarkerDetector.detect, attitude given",
            lambda i: det.detect(images[i], attitude_rad=(0.0, 0.0)),
        ),
        ("MarkerDetector.detect, full pass only", lambda i: full.detect(images[i])),
        ("pad: plain detectMarkers (gray)", lambda i: plain.detectMarkers(pad_grays[i])),
        ("pad: MarkerDetector.detect (pad)", lambda i: pad.detect(pad_images[i])),
        (
            "pad: MarkerDetector.detect (pad), attitude",
            lambda i: pad.detect(pad_images[i], attitude_rad=(0.0, 0.0)),
        ),
    ]
    for _name, fn in pipelines:  # warm-up: first-call allocations, caches
        once(fn)
    # Interleaved: each repeat times every pipeline back to back, so a burst of load from
    # another process hits the baseline and the detector alike; the ratio to the baseline
    # of the same repeat is then far steadier than either time.
    times: dict[str, list[float]] = {name: [] for name, _ in pipelines}
    ratios: dict[str, list[float]] = {name: [] for name, _ in pipelines}
    for _ in range(repeats):
        this = {name: once(fn) for name, fn in pipelines}
        base = this[pipelines[0][0]]
        for name, t in this.items():
            times[name].append(t)
            ratios[name].append(t / base)
    print(
        f"\ntime per 640x360 frame, one OpenCV thread, median of {repeats} interleaved runs x "
        f"{frames} frames (shared machine: noisy); ratio = median over runs of the time / the "
        "same run's plain detectMarkers"
    )
    print(f"| {'pipeline':<44} | ms/frame | min ms | frames/s | x baseline |")
    print(f"|{'-' * 46}|---------:|-------:|---------:|-----------:|")
    for name, _fn in pipelines:
        t = statistics.median(times[name])
        print(
            f"| {name:<44} | {1000 * t:8.3f} | {1000 * min(times[name]):6.3f} | "
            f"{1 / t:8.0f} | {statistics.median(ratios[name]):10.2f} |"
        )
    single = statistics.median(
        t / b
        for t, b in zip(
            times["MarkerDetector.detect (BGR in)"], times[pipelines[0][0]], strict=True
        )
    )
    pad_ratio = statistics.median(
        t / b
        for t, b in zip(
            times["pad: MarkerDetector.detect (pad)"],
            times["MarkerDetector.detect (BGR in)"],
            strict=True,
        )
    )
    print(
        f"pad detect / single-marker detect (same runs): {pad_ratio:.2f}; single-marker "
        f"detect / plain detectMarkers: {single:.2f}; fast pass missed what was wanted in "
        f"{det.full_pass_frames} of {det._frame} single-marker frames"
    )
    print("paper: 24 frames/s")


# ------------------------------------------------------------------- pad coverage


def pad_coverage(seed: int) -> None:
    """Share of views with a pad pose, and with the main marker decoded, by height.

    Own renderer (pads are laid out there), blur 0.6 px, noise 2, libx264; the camera over
    the pad centre and 2 cm off it, yaw every 15 degrees, attitude given.
    """
    from ardrone_autoland.vision.synthetic import RenderEffects as OwnEffects
    from ardrone_autoland.vision.synthetic import SyntheticCamera

    layouts: list[tuple[str, LandingPad]] = [("ring (default)", LandingPad.default())]
    for frac in (1.0, 0.6):
        pad = LandingPad.default(nested=True, nested_cells=frac)
        layouts.append((f"ring + nested {frac:g} cell", pad))
    heights = (0.16, 0.18, 0.2, 0.22, 0.25, 0.3, 0.4, 0.5, 0.7, 1.0)
    fx = OwnEffects(blur_sigma_px=0.6, noise_sigma=2.0, h264=True)
    offsets = ((0.0, 0.0), (0.02, 0.0), (-0.014, 0.014))
    yaws = np.radians(np.arange(0.0, 360.0, 15.0))
    n = len(offsets) * len(yaws)
    print(
        f"\npad coverage: views with a pad pose / with the 13 cm marker decoded / max position "
        f"error (mm), of {n} per height (yaw every 15 deg, over the centre and 2 cm off, "
        "attitude given)"
    )
    print("| layout | " + " | ".join(f"{h:.2f} m" for h in heights) + " |")
    print("|---|" + "---:|" * len(heights))
    rng = np.random.default_rng(seed)
    for name, pad in layouts:
        scene = SyntheticCamera(CAM, pad=pad, seed=seed)
        det = MarkerDetector(CAM, pad=pad)
        cells = []
        for z in heights:
            posed = main_seen = 0
            worst = 0.0
            for yaw in yaws:
                for ox, oy in offsets:
                    img = scene.render_at((ox, oy, z), float(yaw), effects=fx, rng=rng)
                    det.reset()
                    obs = det.detect(img, attitude_rad=(0.0, 0.0))
                    if not obs:
                        continue
                    posed += 1
                    main_seen += pad.main.marker_id in obs[0].marker_ids
                    err = np.subtract(obs[0].camera_position_m, (ox, oy, z))
                    worst = max(worst, float(np.linalg.norm(err)))
            cells.append(f"{posed}/{main_seen}/{1000 * worst:.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


def real_aruco(folder: str) -> None:
    """OpenCV's ChArUco tutorial photos: marker poses against the chessboard-corner pose."""
    from pathlib import Path

    from ardrone_autoland.vision import load_camera
    from ardrone_autoland.vision.boardcheck import (
        charuco_board_pose,
        check_markers,
        marker_attitude_rad,
        marker_pose_from_board,
    )
    from ardrone_autoland.vision.markers import MarkerObservation
    from ardrone_autoland.vision.pose import pose_from_rvec_tvec

    root = Path(folder)
    cam = load_camera(root / "tutorial_camera_charuco.yml")
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, d)
    plain = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters())
    rows: dict[str, list[Any]] = {}
    fallback: dict[str, int] = {}
    for name in ("img_00.jpg", "img_01.jpg"):
        img = cv2.imread(str(root / name))
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        pose = charuco_board_pose(gray, cam, board)
        assert pose is not None
        tilt = marker_attitude_rad(marker_pose_from_board(board, pose, 0, 0.02)[0])
        # Plain OpenCV: ArucoDetector + solvePnP(IPPE_SQUARE), as the issue measured it.
        corners, ids, _ = plain.detectMarkers(gray)
        plain_obs = []
        for c, i in zip(corners, np.asarray(ids).ravel(), strict=True):
            _ok, rvec, tvec = cv2.solvePnP(
                marker_object_points(0.02),
                c.reshape(4, 2).astype(np.float64),
                cam.matrix,
                cam.dist_coeffs,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            r, pos = pose_from_rvec_tvec(rvec, tvec)
            plain_obs.append(
                MarkerObservation(
                    int(i), c.reshape(4, 2), tuple(pos), 0, 0, 0, 0, 0, 1, r_world_cam=r
                )
            )
        det = MarkerDetector(cam, marker_size_m=0.02, dictionary="DICT_6X6_250")
        seeded = MarkerDetector(cam, marker_size_m=0.02, dictionary="DICT_6X6_250")
        seeded.detect(img, attitude_rad=(tilt[0] + math.radians(2), tilt[1] - math.radians(2.2)))
        runs = {
            "plain ArucoDetector + IPPE_SQUARE": plain_obs,
            "MarkerDetector, no prior": det.detect(img),
            "MarkerDetector, board tilt as attitude": MarkerDetector(
                cam, marker_size_m=0.02, dictionary="DICT_6X6_250"
            ).detect(img, attitude_rad=tilt),
            "MarkerDetector, previous pose (3 deg off)": seeded.detect(img),
        }
        for key, obs in runs.items():
            rows.setdefault(key, []).extend(check_markers(obs, board, pose, 0.02))
        for k, v in det.refinement_counts.items():
            fallback[k] = fallback.get(k, 0) + v
    print(
        "\nreal photos (real-aruco/img_00, img_01: 34 markers of 19-32 px, board tilted 21-25 deg)"
    )
    print("| pipeline | flipped, unreported | reported ambiguous | centre error p50/p95/max mm |")
    print("|---|---:|---:|---:|")
    for key, checks in rows.items():
        e = np.array([c.centre_error_m for c in checks]) * 1000
        bad = sum(not c.right_or_reported for c in checks)
        amb = sum(c.ambiguous for c in checks)
        p50, p95 = np.percentile(e, (50, 95))
        print(f"| {key} | {bad} / {len(checks)} | {amb} | {p50:.2f} / {p95:.2f} / {e.max():.2f} |")
    print(f"edge refinement: {fallback} (the rest fell back to cornerSubPix)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--renderer", choices=["sim", "own"], default="sim")
    ap.add_argument("--frames", type=int, default=3, help="frames per sweep position")
    ap.add_argument("--random", type=int, default=300, help="random poses")
    ap.add_argument("--empty", type=int, default=60, help="images without a marker")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timing-only", action="store_true", help="skip the accuracy benches")
    ap.add_argument(
        "--pad-coverage", action="store_true", help="only the landing pad's low-height coverage"
    )
    ap.add_argument(
        "--real-aruco",
        metavar="DIR",
        help="only the real photos: ../shared/fixtures/real-aruco (see its README)",
    )
    args = ap.parse_args()
    if args.real_aruco:
        real_aruco(args.real_aruco)
        return 0
    rng = np.random.default_rng(args.seed)
    try:
        src = Source(args.renderer, args.seed)
    except ImportError as exc:  # the fake drone's renderer is optional here
        print(f"sim renderer unavailable ({exc}); using the own renderer", file=sys.stderr)
        src = Source("own", args.seed)
    print(
        f"vision benchmark: renderer={src.kind}, python {platform.python_version()}, "
        f"OpenCV {cv2.__version__}, {os.cpu_count()} CPUs, seed {args.seed}"
    )

    if args.pad_coverage:
        pad_coverage(args.seed)
        return 0
    if args.timing_only:
        timing(src, args.repeats, 40, rng)
        return 0
    heights = [round(0.3 + 0.05 * i, 2) for i in range(27)]
    res = sweep(
        src, [(0.0, 0.0, h) for h in heights], args.frames, lambda p, t: float(p[2] - t[2]), rng
    )
    print_sweep("height sweep 0.3-1.6 m over the marker centre: height error", 11.2, res, 2)
    offsets = [round(0.02 * i, 2) for i in range(15)]
    res = sweep(
        src,
        [(x, 0.0, 0.78) for x in offsets],
        args.frames,
        lambda p, t: float(math.hypot(p[0] - t[0], p[1] - t[1])),
        rng,
    )
    print_sweep("lateral sweep 0-0.28 m at 0.78 m height: lateral error", 1.8, res, 0)
    random_poses(src, args.random, args.empty, rng)
    timing(src, args.repeats, 40, rng)
    return 0


if __name__ == "__main__":
    sys.exit(main())
