"""Conversions between the wire's values and the ground station's, for the adapters.

The pure layers (``control``, ``estimation``, ``groundstation``) never see a navdata
packet or an AT command: the adapters that own the channels (``mission`` over sockets,
``bench`` in virtual time) convert here, once, at the edge.
"""

from __future__ import annotations

import math

from ardrone_autoland.control.types import Command
from ardrone_autoland.estimation.fusion import NavReading
from ardrone_autoland.protocol.at import HOVER, AtCommand, Pcmd, Ref
from ardrone_autoland.protocol.navdata import DroneState, Navdata

__all__ = ["at_commands_for", "nav_reading_from_navdata", "pcmd_for"]


def nav_reading_from_navdata(navdata: Navdata, received_s: float) -> NavReading | None:
    """The SI reading of a navdata packet, or None if it carries no demo option."""
    demo = navdata.demo
    if demo is None:
        return None
    state = navdata.state
    return NavReading(
        time_s=received_s,
        altitude_m=float(demo.altitude_m),
        vx_m_s=float(demo.vx_m_s),
        vy_m_s=float(demo.vy_m_s),
        vz_m_s=float(demo.vz_m_s),
        theta_rad=float(demo.theta_rad),
        phi_rad=float(demo.phi_rad),
        psi_rad=float(demo.psi_rad),
        battery_pct=float(demo.battery_pct),
        flying=bool(state & DroneState.FLYING),
        emergency=bool(state & DroneState.EMERGENCY),
        ctrl_state=int(demo.ctrl_state),
    )


def pcmd_for(command: Command) -> Pcmd:
    """The progressive PCMD of a move command: each axis clamped to [-1, 1], NaN as 0."""
    values = [command.roll, command.pitch, command.gaz, command.yaw]
    roll, pitch, gaz, yaw = (max(-1.0, min(1.0, v)) if math.isfinite(v) else 0.0 for v in values)
    return Pcmd(roll=roll, pitch=pitch, gaz=gaz, yaw=yaw, progressive=True)


def at_commands_for(command: Command) -> list[AtCommand]:
    """The AT command values that carry ``command`` (sequence numbers are the sender's).

    Emergency is a REF with the emergency bit: the SDK toggles the emergency state on it,
    so the sender stops repeating it once navdata reports the emergency.
    """
    if command.emergency:
        return [Ref(takeoff=False, emergency=True)]
    if command.land:
        return [Ref(takeoff=False)]
    if command.hover:
        return [HOVER]
    return [pcmd_for(command)]
