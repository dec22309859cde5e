"""Read the navdata and video streams of a drone (here: the built-in fake drone).

Both streams are "newest wins": a slow reader gets the latest sample, never a backlog.

    python examples/read_streams.py [--samples 20] [--frames 10]
"""

from __future__ import annotations

import argparse
import asyncio
import logging

import structlog

from ardrone_autoland.drone import Drone
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario

# An application configures logging; keep the library's info lines out of the output.
structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


async def read_navdata(drone: Drone, count: int) -> None:
    # A stream is an async iterator and an async context manager (closed on exit).
    async with drone.navdata() as stream:
        seen = 0
        async for sample in stream:
            seen += 1
            if seen > count:
                break
            demo = sample.demo
            if demo is None:  # bootstrap packets carry no demo option
                continue
            print(
                f"navdata t={sample.received_s:.3f} state={CtrlState(demo.ctrl_state).name:<9} "
                f"altitude={demo.altitude_m:.2f} m battery={demo.battery_pct} % "
                f"vx={demo.vx_m_s:+.2f} vy={demo.vy_m_s:+.2f} m/s"
            )


async def read_frames(drone: Drone, count: int) -> None:
    async with drone.frames() as stream:
        for _ in range(count):
            # receive() is the one-value read: StreamClosedError when the channel closed.
            frame = await stream.receive()
            h, w = frame.image.shape[:2]
            print(f"frame #{frame.frame_number} {w}x{h} received at {frame.received_s:.3f}")


async def main(samples: int, frames: int) -> None:
    async with (
        FakeDrone("127.0.0.1", scenario=Scenario()) as fake,
        Drone(
            "127.0.0.1",
            at_port=fake.at_port,
            navdata_port=fake.navdata_port,
            video_port=fake.video_port,
        ) as drone,
    ):
        await drone.use_camera("bottom")
        # Several consumers may read the same channels at once.
        await asyncio.gather(read_navdata(drone, samples), read_frames(drone, frames))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--frames", type=int, default=10)
    args = parser.parse_args()
    asyncio.run(main(args.samples, args.frames))
