"""Moved: the click options of the Scenario are CLI code, in ``ardrone_autoland.cli.options``.

This alias keeps ``from ardrone_autoland.sim.options import scenario_options`` working. It
resolves the names lazily, so nothing in ``sim`` imports the CLI.
"""

from __future__ import annotations

import importlib
from typing import Any

_MOVED = ("scenario_from_options", "scenario_options")


def __getattr__(name: str) -> Any:
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module("ardrone_autoland.cli.options"), name)
