"""H.264 in one room: decoding the drone's stream, encoding the simulator's camera."""

from ardrone_autoland.h264.decode import H264Decoder
from ardrone_autoland.h264.encode import H264Encoder, split_nal_units, strip_sei

__all__ = ["H264Decoder", "H264Encoder", "split_nal_units", "strip_sei"]
