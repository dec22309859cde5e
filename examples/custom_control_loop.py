"""Use the pure core in your own control loop: estimator + `control.step()`.

`run_landing` does all of this for you; this example shows the pieces, for a ground
station that wants its own loop. Every call below is pure (no I/O, time passed in):

* `estimation.fuse_navdata` / `fuse_vision` update the Kalman filter (a marker fix at
  the time its frame was captured), `estimate_at` propagates it to now;
* `control.step(state, observation, config)` returns the command and the new state.

Runs against the built-in fake drone: flat trim, take off, then the loop lands it.

    python examples/custom_control_loop.py [--timeout-s 30]
"""

from __future__ import annotations

import argparse
import asyncio
import logging

import structlog

from ardrone_autoland import clock
from ardrone_autoland.control import ControllerConfig, ControllerState, Observation, step
from ardrone_autoland.drone import Drone
from ardrone_autoland.estimation import (
    EstimatorParams,
    VisionFix,
    estimate_at,
    fuse_navdata,
    fuse_vision,
    initial_estimator,
)
from ardrone_autoland.geometry import camera_tilt_from_navdata
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision import CameraModel, MarkerDetector
from ardrone_autoland.wire import nav_reading_from_navdata

# An application configures logging; keep the library's info lines out of the output.
structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))

TICK_S = 1 / 30


async def main(timeout_s: float) -> int:
    params = EstimatorParams()
    config = ControllerConfig(strategy="slicing")
    detector = MarkerDetector(CameraModel.ardrone2_bottom(), marker_size_m=0.13)
    scenario = Scenario(seed=2, start_position_m=(0.15, 0.1, 0.0))
    async with (
        FakeDrone("127.0.0.1", scenario=scenario) as fake,
        Drone(
            "127.0.0.1",
            at_port=fake.at_port,
            navdata_port=fake.navdata_port,
            video_port=fake.video_port,
        ) as drone,
    ):
        await drone.use_camera("bottom")
        nav_stream, video_stream = drone.navdata(), drone.frames()
        drone.flat_trim()
        drone.takeoff()
        first = None
        while first is None or first.ctrl_state != CtrlState.HOVERING:
            sample = await nav_stream.receive()
            first = nav_reading_from_navdata(sample.navdata, sample.received_s)
        print(f"hovering at {first.altitude_m:.2f} m")
        now = clock.monotonic_s()
        # Position guess: over the marker at the sonar height; yaw 0 = the current heading.
        est = initial_estimator(now, (0.0, 0.0, first.altitude_m), first.psi_rad, params)
        state = ControllerState()
        latest = first
        frame_task = asyncio.create_task(video_stream.receive())
        deadline = now + timeout_s
        while not state.done and clock.monotonic_s() < deadline:
            # Newest navdata (the stream never queues more than the latest sample).
            try:
                sample = await nav_stream.receive(timeout_s=TICK_S)
                reading = nav_reading_from_navdata(sample.navdata, sample.received_s)
                if reading is not None:
                    latest = reading
                    est = fuse_navdata(est, reading, params)
            except TimeoutError:
                pass
            if frame_task.done():
                frame = frame_task.result()
                capture_s = frame.received_s - 0.1  # about the video latency
                tilt = camera_tilt_from_navdata(latest.theta_rad, latest.phi_rad)
                # Detection is blocking OpenCV work: keep it off the event loop.
                found = await asyncio.to_thread(detector.detect, frame.image, attitude_rad=tilt)
                if found:
                    obs = found[0]
                    est = fuse_vision(
                        est, VisionFix(capture_s, obs.camera_position_m, obs.yaw_rad), params
                    )
                frame_task = asyncio.create_task(video_stream.receive())
            now = clock.monotonic_s()
            observation = Observation(
                time_s=now,
                estimate=estimate_at(est, now, params),
                navdata_time_s=latest.time_s,
                battery_pct=latest.battery_pct,
                flying=latest.flying,
                emergency=latest.emergency,
            )
            previous = state.phase
            command, state = step(state, observation, config)
            if state.phase != previous:
                print(f"{now - deadline + timeout_s:5.1f} s  phase {state.phase.name}")
            if command.land or command.emergency:
                drone.land()
            elif command.hover:
                drone.hover()
            else:
                drone.move(roll=command.roll, pitch=command.pitch, gaz=command.gaz, yaw=command.yaw)
        frame_task.cancel()
        drone.land()
        print(f"final phase {state.phase.name} ({state.reason or 'no abort'})")
        return 0 if state.phase.name == "TOUCHDOWN" else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout-s", type=float, default=40.0)
    raise SystemExit(asyncio.run(main(parser.parse_args().timeout_s)))
