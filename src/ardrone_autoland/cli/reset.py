"""``autoland reset``: take a drone on the ground out of emergency (motors cut).

The AR.Drone 2.0 latches emergency (a crash, a cut-out, a second Ctrl-C, a touchdown cut
that was not cleared) until one more toggle of REF bit 8; `fly` refuses to take off until
then. This sends that toggle only when navdata shows the drone on the ground and still,
and never asks the drone to take off.

Exit status: 0 cleared (or not in emergency); 1 refused (the drone may be airborne or is
moving) or the drone stayed in emergency; 3 the drone cannot be reached.
"""

from __future__ import annotations

import asyncio
import sys

import click

from ardrone_autoland.cli._logging import configure_logging

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_NO_LINK = 3


@click.command("reset")
@click.option("--host", default="192.168.1.1", show_default=True, help="the drone's address")
@click.option("--at-port", type=click.IntRange(1, 65535), default=5556, show_default=True)
@click.option("--navdata-port", type=click.IntRange(1, 65535), default=5554, show_default=True)
@click.option(
    "--timeout-s",
    type=click.FloatRange(0.5, 60.0),
    default=5.0,
    show_default=True,
    help="how long to wait for the drone to be seen still on the ground, then to leave emergency",
)
@click.option("--log-json", is_flag=True, help="structlog JSON lines on stderr")
def command(host: str, at_port: int, navdata_port: int, timeout_s: float, log_json: bool) -> None:
    """Clear the emergency state of a drone that is on the ground (never while flying)."""
    configure_logging(json_lines=True if log_json else None, level=20 if log_json else 30)
    try:
        code = asyncio.run(_reset(host, at_port, navdata_port, timeout_s))
    except KeyboardInterrupt:
        click.echo("interrupted: emergency left as it was", err=True)
        code = 130
    sys.exit(code)


async def _reset(host: str, at_port: int, navdata_port: int, timeout_s: float) -> int:
    from ardrone_autoland.drone import Drone
    from ardrone_autoland.errors import ArdroneError, CommandRefusedError

    try:
        client = Drone(
            host,
            at_port=at_port,
            navdata_port=navdata_port,
            video=False,
            connect_timeout_s=timeout_s,
        )
        async with client as drone:
            try:
                cleared = await drone.clear_emergency(timeout_s=timeout_s)
            except CommandRefusedError as exc:
                click.echo(f"refused: {exc}")
                return EXIT_REFUSED
    except (ArdroneError, OSError) as exc:
        click.echo(f"error: cannot reach the drone at {host}: {exc}")
        return EXIT_NO_LINK
    if cleared:
        click.echo("emergency cleared: the drone is on the ground and ready to fly")
    else:
        click.echo("the drone is not in emergency: nothing to reset")
    return EXIT_OK
