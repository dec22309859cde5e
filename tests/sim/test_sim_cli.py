"""`autoland sim` as a user runs it: one line on stdout when ready, 127.0.0.1 by default."""

from __future__ import annotations

import re
import socket
import subprocess
from collections.abc import Callable

from ardrone_autoland.protocol.navdata import DroneState, parse_navdata


def test_autoland_sim_prints_one_ready_line_and_binds_loopback_by_default(
    start_autoland_sim: Callable[..., tuple[subprocess.Popen[str], str]],
) -> None:
    # No --host: the default must be the loopback address. Ephemeral ports so the test
    # does not need 5554-5556 free.
    ports = [f"--{name}-port=0" for name in ("at", "navdata", "video", "control")]
    proc, line = start_autoland_sim("--duration-s", "2.5", *ports)
    try:
        match = re.fullmatch(
            r"fake AR\.Drone 2\.0 ready on 127\.0\.0\.1: at (\d+)/udp navdata (\d+)/udp "
            r"video (\d+)/tcp control (\d+)/tcp seed 0\n",
            line,
        )
        assert match, line
        navdata_port = int(match.group(2))
        # It answers there: a subscription gets a bootstrap navdata packet back.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(3.0)
            sock.sendto(b"\x01\x00\x00\x00", ("127.0.0.1", navdata_port))
            packet = parse_navdata(sock.recv(4096))
        assert packet.state & DroneState.NAVDATA_BOOTSTRAP
        rest, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0
    assert rest == ""  # one line only: logs go to stderr
