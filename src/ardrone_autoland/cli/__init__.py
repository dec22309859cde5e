"""The `autoland` command line. The only place that configures structlog.

Each sub-command lives in its own module ``ardrone_autoland.cli.<name>`` exposing a click
command called ``command``; they are imported lazily so ``autoland --help`` stays fast and
a broken optional command cannot break the others.
"""

from __future__ import annotations

import importlib
import importlib.util
from importlib.metadata import PackageNotFoundError, version

import click

# name -> module; listed here so `autoland --help` shows them without importing them.
SUBCOMMANDS: dict[str, str] = {
    "fly": "ardrone_autoland.cli.fly",
    "sim": "ardrone_autoland.cli.sim",
    "bench": "ardrone_autoland.cli.bench",
    "calibrate": "ardrone_autoland.cli.calibrate",
    "marker": "ardrone_autoland.cli.marker",
    "replay": "ardrone_autoland.cli.replay",
    "plot": "ardrone_autoland.cli.plot",
    "reset": "ardrone_autoland.cli.reset",
    "view": "ardrone_autoland.cli.view",
}


def _package_version() -> str:
    try:
        return version("ardrone-autoland")
    except PackageNotFoundError:  # running from a source tree without install
        return "0+unknown"


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name, mod in SUBCOMMANDS.items() if _exists(mod))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        module_name = SUBCOMMANDS.get(cmd_name)
        if module_name is None or not _exists(module_name):
            return None
        module = importlib.import_module(module_name)
        command: click.Command = module.command
        return command


def _exists(module_name: str) -> bool:
    return importlib.util.find_spec(module_name) is not None


@click.group(cls=LazyGroup)
@click.version_option(_package_version(), prog_name="autoland")
def main() -> None:
    """Land a Parrot AR.Drone 2.0 precisely on an ArUco marker."""
