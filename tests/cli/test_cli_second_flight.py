"""Issue 15's reproduction as a user runs it: two `autoland fly` against one `autoland sim`.

Before the fix the second run exited 3 ("general:navdata_demo: no ack from the drone"):
the first client left the drone in its multiconfig session, and the second one sent its
first CONFIG without CONFIG_IDS. Then, had it connected, it would have refused to take
off, because the first landing's touchdown cut left the drone in emergency.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys

import pytest


def _free_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


@pytest.mark.slow
def test_two_flights_in_a_row_against_one_autoland_sim() -> None:
    at_port, navdata_port, video_port, control_port = _free_ports(4)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    ports = ["--at-port", str(at_port), "--navdata-port", str(navdata_port)]
    ports += ["--video-port", str(video_port)]
    autoland = [sys.executable, "-m", "ardrone_autoland"]
    sim = subprocess.Popen(
        [*autoland, "sim", *ports, "--control-port", str(control_port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert sim.stdout is not None
        ready, _, _ = select.select([sim.stdout], [], [], 30.0)
        assert ready and "ready" in sim.stdout.readline()
        for flight in (1, 2):
            fly = subprocess.run(
                [
                    *autoland,
                    "fly",
                    "--host",
                    "127.0.0.1",
                    "--marker-id",
                    "0",
                    "--no-record",
                    *ports,
                ],
                capture_output=True,
                text=True,
                env=env,
                timeout=120,
                check=False,
            )
            assert fly.returncode == 0, (flight, fly.stdout, fly.stderr[-2000:])
            assert "landed" in fly.stdout
            assert "ready for the next flight" in fly.stdout
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
