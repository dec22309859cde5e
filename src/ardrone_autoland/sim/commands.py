"""The fake drone's AT side, sans-IO: what the firmware does with the commands it receives.

:class:`CommandState` is fed decoded AT commands with the time they arrived and answers
what the motors should do (:meth:`CommandState.actuator`) and which state bits navdata
should carry (:meth:`CommandState.state_bits`). No sockets, no clock: the server passes
``now_s`` in, so the same rules run under the wall-clock server and in virtual time.

Rules copied from the AR.Drone 2.0 firmware as the Parrot SDK 2.0 developer guide
describes them (section 6, "AT commands"; section 7, "Navdata"):

* A command whose sequence number is not above the last one received is ignored; a
  command with sequence number 1 resets the counter (a client that restarts starts at 1).
* REF bit 9 is takeoff (level, not edge: the drone flies while it is set), bit 8 is the
  emergency toggle: each rising edge flips the latched emergency state (motors cut).
  The base bits are not checked: several clients send only bit 9 or bit 8 and the drone
  obeys.
* CONFIG sets the command ACK bit (6) until the client sends ``CTRL 5,0``. With a
  multiconfig session active (``custom:session_id`` not ``00000000``) a CONFIG is applied
  only right after a ``CONFIG_IDS`` naming that session; otherwise it is dropped and not
  acknowledged, so a client that forgets CONFIG_IDS times out instead of silently working.
* The com watchdog bit (30) is set 50 ms after the last command of any kind; ``COMWDG``
  counts as a command.
* Two seconds without any command (wifi lost) and the drone hovers; if the silence goes
  on it lands (timings in ``DynamicsParams``, applied by ``dynamics.link_lost_command``),
  and it stays landed until the client sends a REF without the takeoff bit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import structlog

from ardrone_autoland.errors import AtCommandError
from ardrone_autoland.protocol import at
from ardrone_autoland.sim.dynamics import ActuatorCommand, DynamicsParams, link_lost_command

log = structlog.get_logger(__name__)

NO_SESSION = "00000000"

# Keys of the 2.0 firmware config file with their factory values (Parrot SDK 2.0 guide,
# section 8). Values are kept as the strings the client sent, like the firmware does.
DEFAULT_CONFIG: dict[str, str] = {
    "general:num_version_config": "1",
    "general:num_version_mb": "33",
    "general:num_version_soft": "2.4.8",
    "general:drone_serial": "XXXXXXXXXX",
    "general:ardrone_name": "fake_ardrone2",
    "general:navdata_demo": "TRUE",
    "general:navdata_options": "105971713",
    "general:com_watchdog": "2",
    "general:video_enable": "TRUE",
    "general:vision_enable": "TRUE",
    "general:vbat_min": "9000",
    "control:euler_angle_max": "0.20943952",
    "control:altitude_max": "3000",
    "control:altitude_min": "50",
    "control:control_vz_max": "700",
    "control:control_yaw": "1.7453293",
    "control:outdoor": "FALSE",
    "control:flight_without_shell": "FALSE",
    "control:flying_mode": "0",
    "control:hovering_range": "1000",
    "control:indoor_euler_angle_max": "0.20943952",
    "control:indoor_control_vz_max": "700",
    "control:indoor_control_yaw": "1.7453293",
    "control:outdoor_euler_angle_max": "0.34906585",
    "control:outdoor_control_vz_max": "1000",
    "control:outdoor_control_yaw": "3.4906585",
    "video:codec_fps": "30",
    "video:video_codec": "129",
    "video:video_channel": "0",
    "video:bitrate_ctrl_mode": "0",
    "video:max_bitrate": "4000",
    "video:video_on_usb": "FALSE",
    "leds:leds_anim": "0,0,0",
    "detect:detect_type": "3",
    "network:ssid_single_player": "ardrone2_fake",
    "network:wifi_mode": "0",
    "pic:ultrasound_freq": "8",
    "custom:application_id": NO_SESSION,
    "custom:profile_id": NO_SESSION,
    "custom:session_id": NO_SESSION,
    "custom:application_desc": "",
    "custom:profile_desc": "",
    "custom:session_desc": "",
}

CTRL_ACK = 5  # CTRL mode ACK_CONTROL_MODE: clears the command ACK bit
CTRL_GET_CONFIG = 4  # CTRL mode CFG_GET_CONTROL_MODE: send the config file on TCP 5559

BOTTOM_CHANNEL = "1"  # video:video_channel: 0 front (ZAP_CHANNEL_HORI), 1 bottom (VERT)


@dataclass(frozen=True, slots=True)
class CommandStats:
    received: int = 0
    ignored_sequence: int = 0
    ignored_config: int = 0
    malformed: int = 0


class CommandState:
    """The firmware's AT command interpreter (sans-IO, h11 style: mutable, time passed in)."""

    def __init__(
        self, *, com_watchdog_s: float = 0.05, params: DynamicsParams | None = None
    ) -> None:
        self.com_watchdog_s = com_watchdog_s
        # The 2 s hover / later land timings live with the flight model's parameters.
        self.params = params if params is not None else DynamicsParams()
        self.config: dict[str, str] = dict(DEFAULT_CONFIG)
        # The firmware stays in bootstrap (header-only navdata) until navdata_demo is sent.
        self.navdata_configured = False
        self.ack = False
        self.last_sequence = 0
        self.last_command_s: float | None = None
        self.stats = CommandStats()
        self.config_requests = 0  # CTRL 4 received; the server answers on the control port
        self._pending_ids: at.ConfigIds | None = None
        self._takeoff = False
        self._emergency_bit = False
        # Latched: each rising edge of REF bit 8 toggles it (so even a pulse shorter than
        # a physics step counts); dynamics cuts the motors while it is set.
        self.emergency = False
        self._pcmd = at.HOVER
        self._link_landed = False

    def assume_flying(self, now_s: float) -> None:
        """Start as if a client had taken off and just sent its last command (airborne
        scenarios): the drone keeps flying, and lands by the link-loss rule if nobody
        takes over."""
        self._takeoff = True
        self.last_command_s = now_s

    # --- input -----------------------------------------------------------------------

    def receive_datagram(self, datagram: bytes, now_s: float) -> list[at.AtCommand]:
        """Decode one AT datagram and apply its commands; returns the ones accepted."""
        try:
            decoded = at.decode(datagram)
        except AtCommandError:
            # The firmware parses command by command: one unknown (AT*ZAP, AT*PWM, ...) or
            # truncated command does not take the valid ones of the datagram with it.
            decoded = []
            *pieces, tail = datagram.split(b"\r")
            if tail.strip():  # a command cut off before its \r is never executed
                self.stats = _bump(self.stats, malformed=1)
            for piece in pieces:
                if not piece.strip():
                    continue
                try:
                    decoded.extend(at.decode(piece.strip() + b"\r"))
                except AtCommandError as exc:
                    self.stats = _bump(self.stats, malformed=1)
                    log.debug("at_malformed", error=str(exc), size_bytes=len(piece))
        return self.receive(decoded, now_s)

    def receive(self, commands: list[tuple[int, at.AtCommand]], now_s: float) -> list[at.AtCommand]:
        accepted: list[at.AtCommand] = []
        for seq, command in commands:
            if seq == 1:
                # A client that (re)starts counts from 1; the firmware resets its counter.
                self.last_sequence = 0
            if seq <= self.last_sequence:
                self.stats = _bump(self.stats, ignored_sequence=1)
                continue
            self.last_sequence = seq
            self.stats = _bump(self.stats, received=1)
            self.last_command_s = now_s
            self._apply(command)
            accepted.append(command)
        return accepted

    def _apply(self, command: at.AtCommand) -> None:
        if isinstance(command, at.Ref):
            self._apply_ref(command)
        elif isinstance(command, at.Pcmd | at.PcmdMag):
            self._pcmd = at.Pcmd(
                roll=command.roll,
                pitch=command.pitch,
                gaz=command.gaz,
                yaw=command.yaw,
                progressive=command.progressive,
            )
        elif isinstance(command, at.ConfigIds):
            self._pending_ids = command
            return  # keep the ids for the CONFIG that follows
        elif isinstance(command, at.Config):
            self._apply_config(command)
        elif isinstance(command, at.Ctrl):
            if command.mode == CTRL_ACK:
                self.ack = False
            elif command.mode == CTRL_GET_CONFIG:
                self.config_requests += 1
        self._pending_ids = None

    def _apply_ref(self, ref: at.Ref) -> None:
        if ref.emergency and not self._emergency_bit:
            self.emergency = not self.emergency
            log.info("emergency_toggled", emergency=self.emergency)
        self._emergency_bit = ref.emergency
        if not ref.takeoff:
            self._link_landed = False  # a land REF re-arms takeoff after a link-loss landing
        self._takeoff = ref.takeoff

    def _apply_config(self, config: at.Config) -> None:
        session = self.config.get("custom:session_id", NO_SESSION)
        ids = self._pending_ids
        self._pending_ids = None
        if (
            session != NO_SESSION
            and config.key != "custom:session_id"
            and (ids is None or ids.session_id != session)
        ):
            self.stats = _bump(self.stats, ignored_config=1)
            log.info("config_ignored", key=config.key, reason="no CONFIG_IDS for session")
            return
        self.config[config.key] = config.value
        if config.key == "general:navdata_demo":
            self.navdata_configured = True
        self.ack = True
        log.debug("config_set", key=config.key, value=config.value)

    # --- output ----------------------------------------------------------------------

    def silence_s(self, now_s: float) -> float:
        """Seconds since the last accepted command (0 before the first one)."""
        return 0.0 if self.last_command_s is None else max(0.0, now_s - self.last_command_s)

    def motion(self, now_s: float) -> ActuatorCommand:
        """What the onboard controller acts on now: the client's command or the link-loss one."""
        pcmd = self._pcmd
        command = ActuatorCommand(
            roll=pcmd.roll,
            pitch=pcmd.pitch,
            gaz=pcmd.gaz,
            yaw=pcmd.yaw,
            progressive=pcmd.progressive,
            fly=self._takeoff and not self._link_landed,
            emergency=self.emergency,
        )
        silence_s = self.silence_s(now_s)
        lost = link_lost_command(command, silence_s, self.params)
        if lost is not command and command.fly and not lost.fly and not self._link_landed:
            # The firmware does not take off again by itself when the link comes back:
            # the client has to send a land REF first (cleared in _apply_ref).
            self._link_landed = True
            log.warning("link_lost_landing", silence_s=silence_s)
        return lost

    def com_watchdog(self, now_s: float) -> bool:
        """State bit 30: no command for more than ``com_watchdog_s``."""
        if self.last_command_s is None:
            return True
        return now_s - self.last_command_s > self.com_watchdog_s

    def link_lost(self, now_s: float) -> bool:
        """State bit 13 (com lost): the 2 s link watchdog has fired."""
        return self.last_command_s is not None and (
            self.silence_s(now_s) >= self.params.link_loss_timeout_s
        )

    @property
    def navdata_demo(self) -> bool:
        return self.config.get("general:navdata_demo", "TRUE").upper() == "TRUE"

    @property
    def bottom_camera(self) -> bool:
        return self.config.get("video:video_channel", "0").strip() == BOTTOM_CHANNEL

    def config_file(self) -> str:
        """The config file as CTRL 4 returns it: ``key = value`` lines."""
        return "".join(f"{key} = {value}\n" for key, value in self.config.items())

    def config_float(self, key: str, default: float) -> float:
        try:
            return float(self.config[key])
        except (KeyError, ValueError):
            return default


def _bump(stats: CommandStats, **deltas: int) -> CommandStats:
    return replace(stats, **{k: getattr(stats, k) + v for k, v in deltas.items()})
