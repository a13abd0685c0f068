"""The ROS 2 messages of a recording that viewers decode without help: CDR encoding and schemas.

Rerun (and Foxglove) turn a few standard ROS 2 messages into plots and geometry on their own:
``std_msgs/msg/String`` on ``/robot_description`` (a URDF: the robot's links), ``sensor_msgs/msg/
JointState`` (named joint positions, velocities and efforts as scalar series) and
``std_msgs/msg/Float64MultiArray`` (scalar series). Our custom ``transfer.Step`` stays the
complete record; these channels are what another tool shows of it.

CDR (OMG XCDR1, little endian): a 4-byte encapsulation header ``00 01 00 00``, then the fields in
order, each primitive aligned to its own size counted from the end of the header; a string is a
uint32 length (with the terminating NUL) and its bytes; a sequence is a uint32 count and its
elements.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

_SEPARATOR = "=" * 80

STRING_TYPE = "std_msgs/msg/String"
STRING_SCHEMA = "string data"

FLOAT_ARRAY_TYPE = "std_msgs/msg/Float64MultiArray"
FLOAT_ARRAY_SCHEMA = f"""std_msgs/MultiArrayLayout layout
float64[] data
{_SEPARATOR}
MSG: std_msgs/MultiArrayLayout
MultiArrayDimension[] dim
uint32 data_offset
{_SEPARATOR}
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
JOINT_STATE_SCHEMA = f"""std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
{_SEPARATOR}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{_SEPARATOR}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

_HEADER = b"\x00\x01\x00\x00"


class _Cdr:
    def __init__(self) -> None:
        self.body = bytearray()

    def _put(self, fmt: str, value: float | int) -> None:
        size = struct.calcsize(fmt)
        self.body.extend(b"\x00" * (-len(self.body) % size))
        self.body.extend(struct.pack("<" + fmt, value))

    def uint32(self, value: int) -> None:
        self._put("I", value)

    def int32(self, value: int) -> None:
        self._put("i", value)

    def string(self, value: str) -> None:
        data = value.encode() + b"\x00"
        self.uint32(len(data))
        self.body.extend(data)

    def strings(self, values: Sequence[str]) -> None:
        self.uint32(len(values))
        for value in values:
            self.string(value)

    def floats(self, values: Sequence[float]) -> None:
        self.uint32(len(values))
        if len(values):
            self.body.extend(b"\x00" * (-len(self.body) % 8))
            self.body.extend(struct.pack(f"<{len(values)}d", *values))

    def bytes(self) -> bytes:
        return _HEADER + bytes(self.body)


def encode_string(text: str) -> bytes:
    cdr = _Cdr()
    cdr.string(text)
    return cdr.bytes()


def decode_string(data: bytes) -> str:
    """The text of an encoded ``std_msgs/msg/String`` (the one ROS 2 message read back here)."""
    if data[:4] != _HEADER or len(data) < 8:
        raise ValueError("not a little-endian CDR message")
    (length,) = struct.unpack_from("<I", data, 4)
    if length == 0 or 8 + length > len(data):
        raise ValueError("string length beyond the message")
    return data[8 : 8 + length - 1].decode()


def encode_float_array(values: Sequence[float]) -> bytes:
    cdr = _Cdr()
    cdr.uint32(0)  # layout.dim: no dimensions, a flat array
    cdr.uint32(0)  # layout.data_offset
    cdr.floats(values)
    return cdr.bytes()


def encode_joint_state(
    time_ns: int,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
) -> bytes:
    cdr = _Cdr()
    cdr.int32(time_ns // 1_000_000_000)
    cdr.uint32(time_ns % 1_000_000_000)
    cdr.string("")  # header.frame_id
    cdr.strings(names)
    for values in (position, velocity, effort):
        cdr.floats(values)
    return cdr.bytes()
