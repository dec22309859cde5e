"""The exception tree. Imports nothing, so every layer may raise these.

Pure code (vision, estimation, control) does not raise for bad data it can survive: the
controller returns an abort as a value. These are for bytes that break the rules, files
that cannot be read and links that die.
"""


class ArdroneError(Exception):
    """Root of every error this package raises on purpose."""


class ProtocolError(ArdroneError):
    """Bytes that break the AR.Drone 2.0 protocol rules."""


class NavdataError(ProtocolError):
    """A navdata datagram that cannot be parsed (bad magic, size, checksum, ...)."""


class PaveError(ProtocolError):
    """A PaVE video header that is invalid."""


class AtCommandError(ProtocolError):
    """An AT command that cannot be encoded (out of range, NaN) or decoded."""


class LinkLostError(ArdroneError):
    """Nothing valid arrived from the drone within the link timeout."""


class DroneRebootedError(LinkLostError):
    """The drone restarted under the client (its navdata began again from boot): the
    flight it was in is over, and the client no longer asks it to take off."""


class ConfigHandshakeError(ArdroneError):
    """The drone did not acknowledge a configuration change in time."""


class StreamClosedError(ArdroneError):
    """A stream was read after it (or its channel) was closed."""


class VideoDecodeError(ArdroneError):
    """H.264 data that the decoder could not turn into an image."""


class CameraFileError(ArdroneError):
    """A camera calibration file that is missing or malformed; names the file and field."""

    def __init__(self, path: str, field: str | None, message: str) -> None:
        self.path = path
        self.field = field
        where = f"{path}: {field}" if field else path
        super().__init__(f"{where}: {message}")


class CalibrationError(ArdroneError):
    """Camera calibration could not be computed from the given views."""


class ConfigError(ArdroneError):
    """A bad landing configuration: unknown key or bad value; names the key."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}")


class MissionAborted(ArdroneError):
    """A landing mission ended without landing on the marker."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class CommandRefusedError(ArdroneError):
    """A drone command refused in the current state (e.g. flat trim while airborne)."""
