"""Simulator throughput: `python benchmarks/bench_sim.py [--repeats N] [--seconds S]`.

A script, not a test: the figures depend on the machine and its load (medians over
``--repeats`` runs, with the spread (max - min) / median so a noisy, shared machine
shows). Measured:

* dynamics ``step`` calls per second (dt 5 ms, flying a progressive command) and sensor
  ``measure`` calls per second;
* bottom-camera render frames per second at 0.3 m (the marker fills the view: the
  worst case, everything supersampled), 1 m and 2 m, with the default effects; the same
  with the 17-marker landing pad (``Scenario(landing_pad=True)``);
* H.264 + PaVE encode frames per second, and render + encode together;
* how many times faster than real time a socketless loop runs: dynamics + sensors at
  200 Hz with render + encode at 30 fps (what the virtual-time landing harness does),
  the same loop without video, and with the ground station's side of the video too
  (PaVE framing, H.264 decode, marker detection): the full per-frame pipeline;
* per-stage costs of a bench trial, in ms: the setup of a trial (renderer for a new
  floor seed, encoder, decoder), and per frame of a descent from 1.3 m to 0.3 m over the
  marker as the harness renders it (no effects): render, encode, decode (BGR, as the
  harness asks for, and gray), detection.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import structlog

from ardrone_autoland.h264 import H264Decoder
from ardrone_autoland.protocol.pave import PaveFramer
from ardrone_autoland.sim.dynamics import (
    ActuatorCommand,
    DynamicsParams,
    SimState,
    step,
)
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.render import (
    DEFAULT_EFFECTS,
    Renderer,
    Scene,
    bottom_camera_rotation_world,
)
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorParams, SensorState, measure
from ardrone_autoland.vision.camera import CameraModel
from ardrone_autoland.vision.markers import MarkerDetector

PHYSICS_HZ = 200

# Wall time by default; --clock cpu times the process's CPU seconds instead (all its
# threads), which on a shared, overloaded machine is closer to "on one idle core".
clock: Callable[[], float] = time.perf_counter
VIDEO_FPS = 30


@dataclass(frozen=True, slots=True)
class Row:
    name: str
    unit: str
    value: float
    spread: float


def median_rate(run: Callable[[], tuple[int, float]], repeats: int) -> tuple[float, float]:
    """``run`` returns (units, seconds); median rate and relative spread over repeats."""
    rates = []
    for _ in range(repeats):
        units, seconds = run()
        rates.append(units / seconds)
    med = statistics.median(rates)
    return med, (max(rates) - min(rates)) / med if med else 0.0


def bench_dynamics(n: int) -> tuple[int, float]:
    params = DynamicsParams()
    rng = np.random.default_rng(0)
    state = SimState.hovering((0.0, 0.0, 1.0))
    cmd = ActuatorCommand(pitch=-0.2, roll=0.1, progressive=True, fly=True)
    start = clock()
    for i in range(n):
        # Alternate commands now and then so the latency FIFO is exercised too.
        state = step(state, cmd if (i // 50) % 2 else ActuatorCommand(fly=True), 0.005, params, rng)
    return n, clock() - start


def bench_sensors(n: int) -> tuple[int, float]:
    params = SensorParams()
    rng = np.random.default_rng(0)
    state = SimState.hovering((0.0, 0.0, 1.0))
    sensor_state = SensorState()
    start = clock()
    for _ in range(n):
        _, sensor_state = measure(state, sensor_state, params, rng)
    return n, clock() - start


def poses(
    n: int, height_m: float
) -> list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]:
    """A gently moving camera above the marker."""
    out = []
    for i in range(n):
        t = i / VIDEO_FPS
        c = np.array([0.01 * np.sin(t), 0.01 * np.cos(t), height_m])
        r = bottom_camera_rotation_world(0.02 * t, 0.02 * np.sin(3 * t), 0.02 * np.cos(2 * t))
        out.append((c, r, (0.05, 0.02, 0.0)))
    return out


def bench_render(renderer: Renderer, height_m: float, n: int) -> tuple[int, float]:
    rng = np.random.default_rng(0)
    ps = poses(n, height_m)
    start = clock()
    for c, r, v in ps:
        renderer.render(c, r, effects=DEFAULT_EFFECTS, velocity_m_s=v, rng=rng)
    return n, clock() - start


def bench_encode(images: list[np.ndarray]) -> tuple[int, float]:
    source = PaveVideoSource()
    start = clock()
    for img in images:
        source.encode(img)
    return len(images), clock() - start


def bench_render_encode(renderer: Renderer, n: int) -> tuple[int, float]:
    rng = np.random.default_rng(0)
    source = PaveVideoSource()
    ps = poses(n, 1.0)
    start = clock()
    for c, r, v in ps:
        source.encode(renderer.render(c, r, effects=DEFAULT_EFFECTS, velocity_m_s=v, rng=rng))
    return n, clock() - start


def bench_loop(
    renderer: Renderer | None, sim_seconds: float, *, ground: bool = False
) -> tuple[int, float]:
    """Socketless closed loop in virtual time; returns (virtual ms, wall s): rate = x RT/1000.

    ``ground`` adds the ground station's video side per frame: PaVE framing, H.264
    decode to BGR and marker detection (the harness's pipeline, without its controller).
    """
    params = DynamicsParams()
    sparams = SensorParams()
    rng_d, rng_s, rng_v = (np.random.default_rng(k) for k in range(3))
    state = SimState.initial()
    sensor_state = SensorState()
    source = PaveVideoSource() if renderer is not None else None
    framer = PaveFramer()
    decoder = H264Decoder()
    detector = MarkerDetector(CameraModel.ardrone2_bottom(), marker_size_m=0.13)
    dt = 1.0 / PHYSICS_HZ
    next_frame_s = 0.0
    steps = round(sim_seconds * PHYSICS_HZ)
    start = clock()
    for i in range(steps):
        t = i * dt
        # Take off, then a crude P-controller back to the marker: a realistic mix of modes.
        if t < 4.0:
            cmd = ActuatorCommand(fly=True)
        else:
            x, y, _ = state.position_m
            cmd = ActuatorCommand(
                roll=float(np.clip(-0.5 * x, -0.2, 0.2)),
                pitch=float(np.clip(0.5 * y, -0.2, 0.2)),
                progressive=True,
                fly=True,
            )
        state = step(state, cmd, dt, params, rng_d)
        _, sensor_state = measure(state, sensor_state, sparams, rng_s)
        if renderer is not None and source is not None and t >= next_frame_s - 1e-9:
            next_frame_s += 1.0 / VIDEO_FPS
            r = bottom_camera_rotation_world(state.yaw_rad, state.theta_rad, state.phi_rad)
            img = renderer.render(
                state.position_m,
                r,
                effects=DEFAULT_EFFECTS,
                velocity_m_s=state.velocity_m_s,
                yaw_rate_rad_s=state.yaw_rate_rad_s,
                rng=rng_v,
            )
            data = b"".join(source.encode(img))
            if ground:
                for frame in framer.feed(data):
                    for image in decoder.decode(frame):
                        detector.detect(image)
    wall = clock() - start
    return round(sim_seconds * 1000), wall


def descent(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Camera poses of a landing: 1.3 m down to 0.3 m over the marker, drifting and turning."""
    out = []
    for i in range(n):
        f = i / max(1, n - 1)
        c = np.array([0.2 * (1 - f) * np.cos(3 * f), -0.12 * (1 - f) * np.sin(3 * f), 1.3 - f])
        r = bottom_camera_rotation_world(0.3 + 0.2 * f, 0.03 * np.sin(9 * f), 0.03 * np.cos(7 * f))
        out.append((c, r))
    return out


STAGES = ("render", "encode", "decode BGR", "decode gray", "detect")


def bench_stages(renderer: Renderer, n: int) -> dict[str, float]:
    """Seconds per frame of each stage over one descent (what a bench trial runs per frame)."""
    camera = renderer.camera
    source = PaveVideoSource(camera.width_px, camera.height_px)
    framer = PaveFramer()
    bgr, gray = H264Decoder(), H264Decoder(gray=True)
    detector = MarkerDetector(camera, marker_size_m=0.13)
    spent = dict.fromkeys(STAGES, 0.0)
    for c, r in descent(n):
        t0 = clock()
        img = renderer.render(c, r)
        t1 = clock()
        frames = framer.feed(b"".join(source.encode(img)))
        t2 = clock()
        images = [im for f in frames for im in bgr.decode(f)]
        t3 = clock()
        for f in frames:
            gray.decode(f)
        t4 = clock()
        for im in images:
            detector.detect(im)
        t5 = clock()
        for name, dt_s in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            spent[name] += dt_s
    return {k: v / n for k, v in spent.items()}


def bench_setup(camera: CameraModel, seeds: range) -> tuple[int, float]:
    """What a trial sets up before its first frame: a renderer for its own floor seed,
    an encoder and a decoder."""
    start = clock()
    for seed in seeds:
        Renderer(camera, Scenario(seed=seed).scene())
        PaveVideoSource(camera.width_px, camera.height_px)
        H264Decoder()
    return len(seeds), clock() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0, help="virtual seconds per loop run")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="what is timed")
    ap.add_argument("--json", help="also write the rows to this file")
    args = ap.parse_args(argv)
    global clock
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    # One OpenCV thread, as `autoland bench` runs its workers: the figures are per core
    # (and OpenCV's idle pool threads would otherwise spin on the CPU clock).
    cv2.setNumThreads(1)
    repeats = args.repeats
    # structlog's default prints every debug event to stdout: the flight model's state
    # changes would flood the table and be timed with it.
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))

    camera = CameraModel.ardrone2_bottom()
    t0 = clock()
    renderer = Renderer(camera, Scene())
    build_s = clock() - t0
    rows: list[Row] = []

    v, s = median_rate(lambda: bench_dynamics(20000), repeats)
    rows.append(Row("dynamics step (dt 5 ms)", "steps/s", v, s))
    v, s = median_rate(lambda: bench_sensors(20000), repeats)
    rows.append(Row("sensors measure", "calls/s", v, s))
    for h in (0.3, 1.0, 2.0):
        v, s = median_rate(functools.partial(bench_render, renderer, h, 90), repeats)
        rows.append(Row(f"render bottom cam at {h} m (+effects)", "frames/s", v, s))
    pad_renderer = Renderer(camera, Scenario(landing_pad=True).scene())
    for h in (0.3, 1.0):
        v, s = median_rate(functools.partial(bench_render, pad_renderer, h, 90), repeats)
        rows.append(Row(f"render landing pad (17 markers) at {h} m", "frames/s", v, s))
    images = [
        renderer.render(
            c, r, effects=DEFAULT_EFFECTS, velocity_m_s=vel, rng=np.random.default_rng(0)
        )
        for c, r, vel in poses(90, 1.0)
    ]
    v, s = median_rate(lambda: bench_encode(images), repeats)
    rows.append(Row("H.264 + PaVE encode 640x360", "frames/s", v, s))
    v, s = median_rate(lambda: bench_render_encode(renderer, 90), repeats)
    rows.append(Row("render + encode at 1 m", "frames/s", v, s))
    v, s = median_rate(lambda: bench_loop(None, args.seconds), repeats)
    rows.append(Row("loop: dynamics+sensors 200 Hz", "x real time", v / 1000.0, s))
    v, s = median_rate(lambda: bench_loop(renderer, args.seconds), repeats)
    rows.append(Row("loop: + render/encode 30 fps", "x real time", v / 1000.0, s))
    v, s = median_rate(lambda: bench_loop(renderer, args.seconds, ground=True), repeats)
    rows.append(Row("loop: + frame/decode/detect (full pipeline)", "x real time", v / 1000.0, s))

    # Per-stage costs, in ms (medians over the repeats).
    stage_runs = [bench_stages(renderer, 90) for _ in range(repeats)]
    for name in STAGES:
        per = [run[name] * 1000.0 for run in stage_runs]
        med = statistics.median(per)
        rows.append(Row(f"stage: {name}", "ms/frame", med, (max(per) - min(per)) / med))
    seeds = iter(range(1000, 10**6, 4))  # a new floor seed for every trial
    v, s = median_rate(lambda: bench_setup(camera, range(next(seeds), next(seeds) + 3)), repeats)
    rows.append(Row("stage: trial setup (renderer, encoder, decoder)", "ms/trial", 1000.0 / v, s))

    print(
        f"# bench_sim: {platform.python_implementation()} {platform.python_version()}, "
        f"{platform.machine()}, {os.cpu_count()} CPUs, repeats={repeats}, "
        f"renderer build {build_s * 1000:.0f} ms, clock {args.clock}"
    )
    print("| what | median | unit | spread |")
    print("|---|---:|---|---:|")
    for row in rows:
        print(f"| {row.name} | {row.value:,.1f} | {row.unit} | {row.spread * 100:.0f} % |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([dataclasses.asdict(row) for row in rows], f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
