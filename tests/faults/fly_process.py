"""`autoland fly` in a subprocess, for the fault tests that need a real process (signals,
SIGKILL): unbuffered output, JSON logs on stderr, a recording folder."""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path

HOST = "127.0.0.1"


async def start_fly(record: Path, *args: str) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "ardrone_autoland",
        "fly",
        "--record",
        str(record),
        "--log-json",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


async def start_fly_at(
    ports: tuple[int, int, int], record: Path, *args: str
) -> asyncio.subprocess.Process:
    """Fly the drone (or fake drone) whose AT, navdata and video ports on loopback these are."""
    at, nav, video = ports
    return await start_fly(
        record,
        "--host",
        HOST,
        "--at-port",
        str(at),
        "--navdata-port",
        str(nav),
        "--video-port",
        str(video),
        *args,
    )
