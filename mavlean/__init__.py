"""mavlean: lean MAVLink 2 codec for the hot messages of the HIL lockstep link.

Byte-identical to pymavlink's ``common`` dialect for unsigned MAVLink 2, with
message layouts derived at import time from pymavlink's generated classes.

>>> enc = Encoder(1, 1)
>>> frame = enc.hil_actuator_controls(
...     time_usec=1, controls=[0.0] * 16, mode=0, flags=0)
>>> [f.msg_id for f in Parser().feed(frame)]
[93]
"""

from .codec import (
    DEFAULT_HOT_IDS,
    MSG_ID_COMMAND_LONG,
    MSG_ID_HEARTBEAT,
    MSG_ID_HIL_ACTUATOR_CONTROLS,
    MSG_ID_HIL_SENSOR,
    MSG_ID_ODOMETRY,
    MSG_ID_SYSTEM_TIME,
    UNKNOWN_COVARIANCE,
    Encoder,
    Frame,
    Parser,
)
from .crc import HAVE_FASTCRC, crc16, crc16_pure
from .layout import CRC_EXTRAS, LAYOUTS, LAYOUTS_BY_NAME, MessageLayout, get_layout, layout_from_class

__all__ = [
    "CRC_EXTRAS",
    "DEFAULT_HOT_IDS",
    "HAVE_FASTCRC",
    "LAYOUTS",
    "LAYOUTS_BY_NAME",
    "MSG_ID_COMMAND_LONG",
    "MSG_ID_HEARTBEAT",
    "MSG_ID_HIL_ACTUATOR_CONTROLS",
    "MSG_ID_HIL_SENSOR",
    "MSG_ID_ODOMETRY",
    "MSG_ID_SYSTEM_TIME",
    "UNKNOWN_COVARIANCE",
    "Encoder",
    "Frame",
    "MessageLayout",
    "Parser",
    "crc16",
    "crc16_pure",
    "get_layout",
    "layout_from_class",
]
