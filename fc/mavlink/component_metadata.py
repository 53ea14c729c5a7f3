"""Component metadata (https://mavlink.io/en/services/component_information.html) as PX4 serves it: COMPONENT_METADATA
(``streams/COMPONENT_METADATA.hpp``) names the general metadata file ``mftp://etc/extras/component_general.json.xz``
and its CRC; that file (``general.schema.json``) names the parameter metadata file
``mftp://etc/extras/parameters.json.xz`` (``parameter.schema.json``, PX4's ``version`` 1), generated from fc's one
parameter table (``fc.params``): name, type, shortDesc / longDesc, units, default, min / max (finite bounds only),
decimalPlaces, group (PX4's group names where PX4 has the prefix), and the allowed values of an enum. Both files are
served over MAVLink FTP (``fc.mavlink.ftp``) and are xz-compressed as PX4's are, in the form QGroundControl's
embedded xz decoder reads (one LZMA2 filter, a CRC32 check, a 1 MiB dictionary).

COMPONENT_METADATA (id 397) is in no dialect of the pymavlink in use: its layout is written out from common.xml's
definition (``time_boot_ms``, ``file_crc`` uint32, ``uri`` char[100]; CRC extra 182, tested against pymavlink's
CRC-extra computation). The CRC in it and in the general file is zlib's CRC-32 of the served (compressed) file,
as PX4's build computes it. COMPONENT_INFORMATION (deprecated, PX4 answers it only from files its build no longer
makes) is not answered: REQUEST_MESSAGE for it is UNSUPPORTED.
"""

from __future__ import annotations

import json
import lzma
import math
import struct
import zlib
from collections.abc import Sequence
from functools import cached_property
from typing import Any

from fc.params import ALL_PARAMS, ParamDef
from mavlean import Encoder

__all__ = [
    "COMPONENT_METADATA",
    "GENERAL_PATH",
    "PARAMETERS_PATH",
    "MetadataFiles",
    "compress",
    "parameter_metadata",
]

COMPONENT_METADATA = 397
COMPONENT_METADATA_CRC_EXTRA = 182
_PACK = struct.Struct("<II100s").pack
COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_PARAMETER = 1

GENERAL_PATH = "etc/extras/component_general.json.xz"
PARAMETERS_PATH = "etc/extras/parameters.json.xz"

#: PX4's parameter groups by name prefix (fc's own prefixes get names of their own); others: the prefix.
GROUPS = {
    "MDL": "Controller Model", "POS": "Position Control", "ATT": "Attitude Control",
    "ESO": "Extended State Observer", "LIM": "Control Limits", "RATE": "Loop Rates",
    "COM": "Commander", "NAV": "Mission", "MIS": "Mission", "GF": "Geofence",
    "MPC": "Multicopter Position Control", "RTL": "Return Mode", "BAT": "Battery Calibration",
    "BAT1": "Battery Calibration", "SIM": "SITL", "HTE": "Hover Thrust Estimator",
}
_TYPES = {6: "Int32", 9: "Float"}


def compress(data: bytes) -> bytes:
    """xz as QGroundControl's decoder (xz-embedded) reads it: LZMA2 only, CRC32 check, 1 MiB dictionary."""
    return lzma.compress(data, format=lzma.FORMAT_XZ, check=lzma.CHECK_CRC32,
                         filters=[{"id": lzma.FILTER_LZMA2, "preset": 6, "dict_size": 1 << 20}])


def _decimals(d: ParamDef) -> int:
    if d.is_int:
        return 0
    text = f"{float(d.default):.7f}".rstrip("0")
    return min(7, max(3, len(text.partition(".")[2])))


def _short(d: ParamDef) -> str:
    suffix = f" ({d.path})"
    return d.description[:-len(suffix)] if d.path and d.description.endswith(suffix) else d.description


def parameter_entry(d: ParamDef) -> dict[str, Any]:
    """One parameter as parameter.schema.json describes it."""
    long = [d.description + "."]
    if d.values is None:
        long.append(f"Range {d.range_text()}" + (f" {d.unit}." if d.unit else "."))
    if d.refused:
        long.append("Refused: " + "; ".join(f"{k} {v}" for k, v in d.refused.items()) + ".")
    if d.divides:
        long.append(f"Must divide {d.divides}.")
    entry: dict[str, Any] = {
        "name": d.name, "type": _TYPES[d.type], "shortDesc": _short(d), "longDesc": " ".join(long),
        "units": d.unit, "default": d.default, "decimalPlaces": _decimals(d),
        "group": GROUPS.get(d.name.split("_")[0], d.name.split("_")[0]),
    }
    if math.isfinite(d.min):
        entry["min"] = d.min
    if math.isfinite(d.max):
        entry["max"] = d.max
    if d.values is not None:
        entry["values"] = [{"value": k, "description": v} for k, v in d.values.items()]
    return entry


def parameter_metadata(table: Sequence[ParamDef] = ALL_PARAMS) -> dict[str, Any]:
    """The parameter metadata document of ``table``."""
    return {"version": 1, "parameters": [parameter_entry(d) for d in table]}


class MetadataFiles:
    """The served metadata files (root-relative path -> bytes), built on first use."""

    def __init__(self, table: Sequence[ParamDef] = ALL_PARAMS) -> None:
        self.table = tuple(table)

    @cached_property
    def parameters(self) -> bytes:
        return compress(json.dumps(parameter_metadata(self.table), separators=(",", ":")).encode())

    @cached_property
    def general(self) -> bytes:
        doc = {"version": 1, "metadataTypes": [
            {"type": COMP_METADATA_TYPE_PARAMETER, "uri": "mftp://" + PARAMETERS_PATH,
             "fileCrc": zlib.crc32(self.parameters)},
        ]}
        return compress(json.dumps(doc, separators=(",", ":")).encode())

    def files(self) -> dict[str, Any]:
        """For ``fc.mavlink.ftp.FtpTree``: each path with the callable that builds its bytes."""
        return {GENERAL_PATH: lambda: self.general, PARAMETERS_PATH: lambda: self.parameters}

    def component_metadata(self, encoder: Encoder, time_boot_ms: int) -> bytes:
        """COMPONENT_METADATA: the general file's URI and CRC."""
        payload = _PACK(time_boot_ms & 0xFFFFFFFF, zlib.crc32(self.general), ("mftp://" + GENERAL_PATH).encode())
        return encoder.encode_frame(COMPONENT_METADATA, COMPONENT_METADATA_CRC_EXTRA, payload)
