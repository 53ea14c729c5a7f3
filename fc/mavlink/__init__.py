"""fc's MAVLink side: the UDP transport, the plant link (lockstep), the GCS/API links and their telemetry."""

from .gcs import Command, GcsLink, ModeRequest, PositionTarget, Request
from .link import Address, UdpLink, parse_hostport, resolve, udp_url
from .plant import NEW, REPEAT, RESTART, STALE, PlantLink, classify
from .telemetry import Outbox, time_boot_ms

__all__ = [
    "NEW",
    "REPEAT",
    "RESTART",
    "STALE",
    "Address",
    "Command",
    "GcsLink",
    "ModeRequest",
    "Outbox",
    "PlantLink",
    "PositionTarget",
    "Request",
    "UdpLink",
    "classify",
    "parse_hostport",
    "resolve",
    "time_boot_ms",
    "udp_url",
]
