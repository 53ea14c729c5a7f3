"""The world's failures commanded through fc: a COMMAND_LONG MAV_CMD_INJECT_FAILURE on the plant link, answered
with one COMMAND_ACK (docs/sitl.md, "Failure injection"; the failures themselves are simlink.world.faults)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mavlean import Encoder
from simlink.world.pipeline import World
from sitl_common import failures


class FaultCommands:
    """``__call__(frame)``: apply one forwarded failure to ``world`` and send its COMMAND_ACK through ``send``,
    numbered by the link record's sequence (the state datagrams share it)."""

    def __init__(self, *, world: World, encoder: Encoder, record: np.void | np.ndarray,
                 send: Callable[[bytes], None], event: Callable[[str, str], None]) -> None:
        self.world, self.encoder, self.record, self.send, self.event = world, encoder, record, send, event

    def __call__(self, frame: Any) -> None:
        fields = failures.decode_fields(frame)
        result, request_id, text = self.world.faults.answer(fields, self.world.t_us * 1e-6)  # type: ignore[arg-type]
        self.event("failure", text)
        enc = self.encoder
        enc.seq = int(self.record["seq"])
        self.send(failures.encode_ack(enc, command=int(fields[0]), result=result, request_id=request_id))
        self.record["seq"] = enc.seq
