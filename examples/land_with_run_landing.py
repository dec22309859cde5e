"""Land from a script: `run_landing` inside your own asyncio program.

Runs against the built-in fake drone on 127.0.0.1 (ephemeral ports), so it is safe to try
anywhere. For a real AR.Drone 2.0, connect to it instead:
``async with Drone("192.168.1.1") as drone:`` (and read docs/real-drone.md first).

    python examples/land_with_run_landing.py [--record DIR]
"""

from __future__ import annotations

import argparse
import asyncio
import logging
from pathlib import Path

import structlog

from ardrone_autoland.config import LandingConfig, config_from_dict
from ardrone_autoland.drone import Drone
from ardrone_autoland.mission import MissionUpdate, run_landing
from ardrone_autoland.recorder import FlightRecorder
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

# An application configures logging; keep the library's info lines out of the output.
structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


class Show:
    """Called after every controller tick; prints about twice a second."""

    def __init__(self) -> None:
        self.last_s = -1.0

    def __call__(self, update: MissionUpdate) -> None:
        if update.t_s - self.last_s >= 0.5 and update.position_m:
            self.last_s = update.t_s
            x, y, z = update.position_m
            print(f"{update.t_s:5.1f} s  {update.phase:<9} x {x:+.3f} y {y:+.3f} h {z:.2f} m")


async def main(record: Path | None, timeout_s: float) -> int:
    # Any tunable of the TOML file can be set from code too (same dotted keys).
    config: LandingConfig = config_from_dict({"mission": {"mission_timeout_s": timeout_s}})
    scenario = Scenario(seed=1, start_position_m=(0.3, -0.2, 0.0))
    async with (
        FakeDrone("127.0.0.1", scenario=scenario) as fake,
        Drone(
            "127.0.0.1",
            at_port=fake.at_port,
            navdata_port=fake.navdata_port,
            video_port=fake.video_port,
        ) as drone,
    ):
        recorder = FlightRecorder(record).open({"config": {}}) if record else None
        try:
            result = await run_landing(drone, config, recorder=recorder, on_update=Show())
        finally:
            if recorder is not None:
                recorder.close()
        x, y, _ = fake.truth.position_m
        print(
            f"result: {result.reason}; {result.detections} of {result.frames} frames "
            f"showed the marker; true distance {100 * (x * x + y * y) ** 0.5:.1f} cm"
        )
        return 0 if result.landed else 1


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", type=Path, help="write a flight recording here")
    parser.add_argument("--timeout-s", type=float, default=60.0)
    args = parser.parse_args()
    raise SystemExit(asyncio.run(main(args.record, args.timeout_s)))
