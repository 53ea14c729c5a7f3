"""The connect-sequence messages a GCS asks PX4 for besides AUTOPILOT_VERSION: the standard-modes protocol
(AVAILABLE_MODES, CURRENT_MODE, AVAILABLE_MODES_MONITOR, after PX4 1.15's ``streams/AVAILABLE_MODES.hpp`` /
``CURRENT_MODE.hpp`` and ``lib/modes/standard_modes.hpp``) and PROTOCOL_VERSION (``Mavlink::send_protocol_version``).

The standard-modes messages are in MAVLink's ``development.xml``, not ``common.xml``: their layouts come from
pymavlink's ``development`` dialect. PROTOCOL_VERSION (id 300) was deprecated in common.xml (2025-11) and is in
no dialect of the pymavlink in use, so its layout is written out here from its last definition: ``version``,
``min_version``, ``max_version`` (uint16), ``spec_version_hash``, ``library_version_hash`` (uint8[8]), CRC extra
217 (that definition's, tested against pymavlink's CRC-extra computation).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from pymavlink.dialects.v20 import development as _dev

from fc.commander import LAND, LOITER, MISSION, OFFBOARD, ORBIT, POSCTL, RTL, TAKEOFF, px4_custom_mode
from mavlean import Encoder, layout_from_class

AVAILABLE_MODES_LAYOUT = layout_from_class(_dev.MAVLink_available_modes_message)
CURRENT_MODE_LAYOUT = layout_from_class(_dev.MAVLink_current_mode_message)
AVAILABLE_MODES_MONITOR_LAYOUT = layout_from_class(_dev.MAVLink_available_modes_monitor_message)
AVAILABLE_MODES = AVAILABLE_MODES_LAYOUT.msg_id
CURRENT_MODE = CURRENT_MODE_LAYOUT.msg_id
AVAILABLE_MODES_MONITOR = AVAILABLE_MODES_MONITOR_LAYOUT.msg_id

PROTOCOL_VERSION = 300
PROTOCOL_VERSION_CRC_EXTRA = 217
_PACK_PROTOCOL_VERSION = struct.Struct("<HHH8s8s").pack
#: PX4: ``version`` = the link's protocol (MAVLink 2: 200), ``min_version`` 100, ``max_version`` 200; PX4 fills
#: ``library_version_hash`` with its MAVLink library's git hash and leaves ``spec_version_hash`` zero; fc has no
#: such library: both zero.
PROTOCOL_VERSION_FIELDS = (200, 100, 200, bytes(8), bytes(8))

MAV_MODE_PROPERTY_ADVANCED = _dev.MAV_MODE_PROPERTY_ADVANCED
MAV_MODE_PROPERTY_NOT_USER_SELECTABLE = _dev.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE


class ModeInfo(NamedTuple):
    """One mode fc flies as AVAILABLE_MODES describes it."""

    mode: tuple[int, int]  # (main, sub), fc.commander
    nav_state: int  # PX4's vehicle_status NAVIGATION_STATE (AVAILABLE_MODES lists modes in this order)
    standard_mode: int  # MAV_STANDARD_MODE (PX4's getStandardModeFromNavState, multicopter)
    name: str  # PX4's mode_util::nav_state_names, sent only for a NON_STANDARD mode
    properties: int


#: fc's modes in PX4's nav-state order. PX4's standard modes for a multicopter: POSCTL is POSITION_HOLD,
#: AUTO.RTL SAFE_RECOVERY, AUTO.MISSION MISSION, AUTO.LAND LAND, AUTO.TAKEOFF TAKEOFF; AUTO.LOITER ("Hold") and
#: OFFBOARD ("Offboard", PX4's isAdvanced) have none; the orbit is ORBIT. All but the orbit are selectable
#: (DO_SET_MODE, SET_MODE); the orbit is entered by MAV_CMD_DO_ORBIT only (its parameters), so NOT_USER_SELECTABLE.
MODES: tuple[ModeInfo, ...] = (
    ModeInfo(POSCTL, 2, _dev.MAV_STANDARD_MODE_POSITION_HOLD, "Position", 0),
    ModeInfo(MISSION, 3, _dev.MAV_STANDARD_MODE_MISSION, "Mission", 0),
    ModeInfo(LOITER, 4, _dev.MAV_STANDARD_MODE_NON_STANDARD, "Hold", 0),
    ModeInfo(RTL, 5, _dev.MAV_STANDARD_MODE_SAFE_RECOVERY, "Return", 0),
    ModeInfo(OFFBOARD, 14, _dev.MAV_STANDARD_MODE_NON_STANDARD, "Offboard", MAV_MODE_PROPERTY_ADVANCED),
    ModeInfo(TAKEOFF, 17, _dev.MAV_STANDARD_MODE_TAKEOFF, "Takeoff", 0),
    ModeInfo(LAND, 18, _dev.MAV_STANDARD_MODE_LAND, "Land", 0),
    ModeInfo(ORBIT, 21, _dev.MAV_STANDARD_MODE_ORBIT, "Orbit", _dev.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE),
)
_BY_MODE = {m.mode: m for m in MODES}


def standard_mode(mode: tuple[int, int]) -> int:
    """MAV_STANDARD_MODE of fc's (main, sub) mode (NON_STANDARD for one without)."""
    info = _BY_MODE.get((int(mode[0]), int(mode[1])))
    return _dev.MAV_STANDARD_MODE_NON_STANDARD if info is None else info.standard_mode


def available_modes(encoder: Encoder, index: int) -> bytes:
    """AVAILABLE_MODES as PX4 answers REQUEST_MESSAGE(435, param2 = ``index``): 0 every mode (one message each,
    ``mode_index`` from 1), 1..n that one; b"" for an index beyond (PX4 sends nothing, yet ACCEPTs)."""
    n = len(MODES)
    picked = list(enumerate(MODES, 1)) if index == 0 else [(index, MODES[index - 1])] if 1 <= index <= n else []
    out = []
    for i, info in picked:
        name = b"" if info.standard_mode != _dev.MAV_STANDARD_MODE_NON_STANDARD else info.name.encode("ascii")
        payload = AVAILABLE_MODES_LAYOUT.pack_fields(n, i, info.standard_mode, px4_custom_mode(*info.mode),
                                                     info.properties, name)
        out.append(encoder.encode_frame(AVAILABLE_MODES, AVAILABLE_MODES_LAYOUT.crc_extra, payload))
    return b"".join(out)


def current_mode(encoder: Encoder, mode: tuple[int, int], intended_custom_mode: int) -> bytes:
    """CURRENT_MODE: the standard mode and PX4 custom mode in force, and the one the user last asked for."""
    payload = CURRENT_MODE_LAYOUT.pack_fields(standard_mode(mode), px4_custom_mode(*mode), intended_custom_mode)
    return encoder.encode_frame(CURRENT_MODE, CURRENT_MODE_LAYOUT.crc_extra, payload)


def available_modes_monitor(encoder: Encoder) -> bytes:
    """AVAILABLE_MODES_MONITOR, sequence 0: fc's set of modes never changes (PX4 streams the message only after a
    change; fc answers a REQUEST_MESSAGE for it)."""
    payload = AVAILABLE_MODES_MONITOR_LAYOUT.pack_fields(0)
    return encoder.encode_frame(AVAILABLE_MODES_MONITOR, AVAILABLE_MODES_MONITOR_LAYOUT.crc_extra, payload)


def protocol_version(encoder: Encoder) -> bytes:
    """PROTOCOL_VERSION (MAVLink 2 in use, 1 and 2 supported)."""
    return encoder.encode_frame(PROTOCOL_VERSION, PROTOCOL_VERSION_CRC_EXTRA,
                                _PACK_PROTOCOL_VERSION(*PROTOCOL_VERSION_FIELDS))
