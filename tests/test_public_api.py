"""The package's public names resolve and the CLI entry point answers."""

from __future__ import annotations

import subprocess
import sys

import pytest

import ardrone_autoland


@pytest.mark.parametrize("name", ardrone_autoland.__all__)
def test_every_public_name_resolves(name: str) -> None:
    assert getattr(ardrone_autoland, name) is not None


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no_such_thing"):
        _ = ardrone_autoland.no_such_thing


def test_cli_version_and_help() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "ardrone_autoland", "--version"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert ardrone_autoland.__version__ in out
    helptext = subprocess.run(
        [sys.executable, "-m", "ardrone_autoland", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for command in ("fly", "sim", "bench", "calibrate", "marker", "replay", "plot"):
        assert command in helptext
