"""The fake drone logs where it touched the floor: the ground truth of a landing for
whoever flies `autoland sim` from another process (benchmarks/bench_fly_host.py)."""

from __future__ import annotations

import math
from dataclasses import replace

from structlog.testing import capture_logs

from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim.fake_drone import FakeDrone
from ardrone_autoland.sim.scenario import Scenario


def test_touchdown_is_logged_with_the_distance_to_the_marker() -> None:
    drone = FakeDrone("127.0.0.1", scenario=Scenario(seed=1))
    # Falling with the motors cut, 1 cm above the floor, 3 cm and 4 cm off the marker.
    state = drone._state
    drone._state = replace(
        state,
        position_m=(0.03, 0.04, 0.01),
        velocity_m_s=(0.0, 0.0, -1.0),
        emergency=True,
        ctrl_state=CtrlState.DEFAULT,
    )
    with capture_logs() as logs:
        for k in range(20):
            drone._step(0.005, k * 0.005)
    touchdowns = [e for e in logs if e["event"] == "sim_touchdown"]
    assert len(touchdowns) == 1
    assert math.isclose(touchdowns[0]["marker_distance_m"], 0.05, abs_tol=0.002)
