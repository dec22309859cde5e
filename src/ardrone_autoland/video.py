"""Moved to :mod:`ardrone_autoland.h264` (decode and encode together); kept for imports."""

from ardrone_autoland.h264.decode import H264Decoder

__all__ = ["H264Decoder"]
