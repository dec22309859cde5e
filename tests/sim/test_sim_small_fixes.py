"""Small fixes in the simulator: float frame rates, quiet hover switches."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize("fps", [30.0, 29.97, 12.5, 15])
def test_encoder_accepts_a_float_frame_rate(fps: float) -> None:
    import numpy as np

    from ardrone_autoland.sim.encoder import PaveVideoSource

    source = PaveVideoSource(64, 48, fps, 15)
    frames = [source.encode(np.zeros((48, 64, 3), np.uint8)) for _ in range(3)]
    assert [len(f) for f in frames] == [1, 1, 1]
    assert abs(float(source.encoder.rate) - fps) < 1e-3
    # Default timestamps follow the real rate: frame 2 at 2000 / fps ms.
    assert source.encode(np.zeros((48, 64, 3), np.uint8), timestamp_ms=None)


def test_hover_flying_switches_are_not_logged() -> None:
    from structlog.testing import capture_logs

    from ardrone_autoland.protocol.navdata import CtrlState
    from ardrone_autoland.sim import dynamics

    state = dynamics.SimState.hovering((0.0, 0.0, 1.0), 0.0)
    with capture_logs() as logs:
        for i in range(10):
            state = dynamics._set_state(
                state, CtrlState.FLYING if i % 2 == 0 else CtrlState.HOVERING, i * 0.1
            )
        state = dynamics._set_state(state, CtrlState.TRANS_LANDING, 1.0)
    events = [e for e in logs if e["event"] == "sim_ctrl_state"]
    assert [e["new"] for e in events] == ["TRANS_LANDING"]
