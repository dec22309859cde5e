"""``autoland view DIR``: a recorded flight in the ground-station page (slider, play, pause).

The page is the one ``autoland fly --view`` serves live, fed from ``flight.jsonl`` and
``video.mp4`` instead of the mission (see docs/view.md). Runs until Ctrl-C.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from pathlib import Path

import click

from ardrone_autoland.cli._logging import configure_logging

DEFAULT_PORT = 8765  # ardrone_autoland.view.DEFAULT_PORT, without importing it for --help


@click.command("view")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--view-port",
    "port",
    type=click.IntRange(0, 65535),
    default=DEFAULT_PORT,
    show_default=True,
    help="port of the page (0: any free port)",
)
@click.option(
    "--view-host",
    "host",
    default="127.0.0.1",
    show_default=True,
    help="address to bind (loopback unless you say otherwise)",
)
def command(directory: Path, port: int, host: str) -> None:
    """Show the flight recorded in DIRECTORY in the browser view (Ctrl-C stops)."""
    from ardrone_autoland.view import missing_dependency

    problem = missing_dependency()
    if problem is not None:
        raise click.ClickException(problem)
    configure_logging(level=30)
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(_serve(directory, host, port))


async def _serve(directory: Path, host: str, port: int) -> None:
    from ardrone_autoland.view import ViewOptions, start_replay_view
    from ardrone_autoland.view.server import is_loopback

    if not is_loopback(host):
        click.echo(f"warning: the view is reachable from other machines on {host}", err=True)
    click.echo(f"reading {directory} ...", err=True)
    try:
        server = await start_replay_view(directory, ViewOptions(host=host, port=port))
    except (OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"view: {server.url}", err=True)
    sys.stderr.flush()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    try:
        await stop.wait()
    finally:
        await server.close()
