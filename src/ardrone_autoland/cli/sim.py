"""`autoland sim`: run the fake AR.Drone 2.0 on the real ports until Ctrl-C.

Any AR.Drone 2.0 client (ours, ardrone-sdk, node-ar-drone, ...) pointed at the host flies
it. It binds 127.0.0.1 unless told otherwise: the simulator is for the local machine, and
binding every interface on the real ports would answer anything on the network.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import logging
import signal
import sys

import click

from ardrone_autoland.cli._logging import configure_logging
from ardrone_autoland.cli.options import BIND_PORT, NON_NEGATIVE, scenario_options
from ardrone_autoland.protocol.at import AT_PORT, NAVDATA_PORT, VIDEO_PORT
from ardrone_autoland.sim.fake_drone import CONTROL_PORT, FakeDrone
from ardrone_autoland.sim.scenario import Scenario


async def serve(
    scenario: Scenario,
    *,
    host: str,
    at_port: int,
    navdata_port: int,
    video_port: int,
    control_port: int,
    duration_s: float | None,
) -> None:
    async with FakeDrone(
        host,
        at_port,
        navdata_port,
        video_port,
        scenario,
        control_port=control_port,
    ) as drone:
        # `kill` stops it as cleanly as Ctrl-C: sockets closed, worker thread joined.
        task = asyncio.current_task()
        if task is not None:
            with contextlib.suppress(NotImplementedError, RuntimeError):
                asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, task.cancel)
        # One line on stdout when ready, so scripts and tests can wait for it.
        click.echo(
            f"fake AR.Drone 2.0 ready on {host}: at {drone.at_port}/udp "
            f"navdata {drone.navdata_port}/udp video {drone.video_port}/tcp "
            f"control {drone.control_port}/tcp seed {scenario.seed}"
        )
        if duration_s is None:
            await asyncio.Event().wait()  # until Ctrl-C cancels us
        else:
            await asyncio.sleep(duration_s)


@click.command("sim")
@click.option("--host", default="127.0.0.1", show_default=True, help="address to bind")
@click.option(
    "--at-port", type=BIND_PORT, default=AT_PORT, show_default=True, help="AT commands (UDP)"
)
@click.option(
    "--navdata-port", type=BIND_PORT, default=NAVDATA_PORT, show_default=True, help="navdata (UDP)"
)
@click.option(
    "--video-port", type=BIND_PORT, default=VIDEO_PORT, show_default=True, help="video (TCP)"
)
@click.option(
    "--control-port",
    type=BIND_PORT,
    default=CONTROL_PORT,
    show_default=True,
    help="config file (TCP)",
)
@click.option(
    "--duration-s", type=NON_NEGATIVE, default=None, help="stop after this long (default: Ctrl-C)"
)
@click.option("--verbose", "-v", is_flag=True, help="debug logging")
@scenario_options
def command(
    host: str,
    at_port: int,
    navdata_port: int,
    video_port: int,
    control_port: int,
    duration_s: float | None,
    verbose: bool,
    scenario: Scenario,
) -> None:
    """Run a fake AR.Drone 2.0 (AT 5556, navdata 5554, video 5555) until Ctrl-C."""
    configure_logging(level=logging.DEBUG if verbose else logging.INFO)
    try:
        with contextlib.suppress(KeyboardInterrupt, asyncio.CancelledError):
            asyncio.run(
                serve(
                    scenario,
                    host=host,
                    at_port=at_port,
                    navdata_port=navdata_port,
                    video_port=video_port,
                    control_port=control_port,
                    duration_s=duration_s,
                )
            )
    except OSError as exc:  # a port in use (a second `autoland sim`), an unknown host
        hint = " (is another `autoland sim` running?)" if exc.errno == errno.EADDRINUSE else ""
        click.echo(f"error: cannot serve on {host}: {exc.strerror or exc}{hint}", err=True)
        sys.exit(1)
