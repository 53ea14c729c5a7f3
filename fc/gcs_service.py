"""The GCS-link services of the process that are not the vehicle (PX4's mavlink module keeps them apart the same
way): parameters (``fc.params``: PARAM_* and MAV_CMD_PREFLIGHT_STORAGE), telemetry stream requests
(SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_PROTOCOL_VERSION), TIMESYNC and
PING, MAVLink 2 signing (SETUP_SIGNING, the warning for links open beyond this machine unsigned), MAVLink FTP
(``fc.mavlink.ftp``: one server per link over the component metadata and the onboard logs directory) and
COMPONENT_METADATA (``fc.mavlink.component_metadata``). Everything else a GCS link decodes goes to the vehicle
core (``fc.vehicle``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

from fc.commander import (
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
)
from fc.mavlink import ftp
from fc.mavlink import standard_modes as sm
from fc.mavlink import telemetry as tm
from fc.mavlink.assembly import stream_frame
from fc.mavlink.component_metadata import COMPONENT_METADATA, MetadataFiles
from fc.mavlink.gcs import MSG_ID_PING, Command, FtpRequest, GcsLink, ParamRequest, SetupSigning, TimeRequest
from fc.mavlink.link import Address
from fc.mavlink.signing import VehicleSigning
from fc.mavlink.telemetry import Streams, time_boot_ms
from fc.onboard_logs import LOG_GLOB
from fc.outputs import Outputs
from fc.params import (
    MAV_CMD_PREFLIGHT_STORAGE,
    MSG_ID_PARAM_REQUEST_LIST,
    MSG_ID_PARAM_REQUEST_READ,
    ParamServer,
    storage_command,
)
from fc.vehicle import Vehicle


def is_loopback(addr: Address) -> bool:
    """Only this machine can reach a socket bound to ``addr``."""
    return addr[0].startswith("127.")


class GcsServices:
    """The services above for ``links``; ``signing`` is the vehicle's (None: unsigned), replaced by SETUP_SIGNING."""

    def __init__(self, vehicle: Vehicle, links: Sequence[GcsLink], streams: dict[str, Streams], out: Outputs, *,
                 signing: VehicleSigning | None, setup_signing: bool, params_path: Path | None,
                 params_save: Path | None, reset_due: Callable[[], None], log_dir: Path | None = None) -> None:
        self.vehicle = vehicle
        self.links = tuple(links)
        self.streams = streams
        self.out = out
        self.param_store = vehicle.param_store
        self.param_server = ParamServer(self.param_store)
        self.signing = signing
        self.setup_signing_enabled = setup_signing
        self.setup_signing_refused = 0
        self.params_path = params_path
        self.params_save = params_save
        self._reset_due = reset_due
        # MAVLink FTP: the metadata files (PX4's /etc/extras) and the onboard logs directory (PX4 SITL's /log).
        self.metadata = MetadataFiles(self.param_store.table)
        logs = ftp.Mount(log_dir, LOG_GLOB, subdirs=False) if log_dir is not None else None  # fc.onboard_logs' files
        tree = ftp.FtpTree(files=self.metadata.files(), mounts={"log": logs} if logs is not None else None)
        self.ftp = {link.name: ftp.FtpServer(tree) for link in self.links}
        self.ftp_active = False  # a burst streams or a session is open: the shell calls ftp_pump (a plain flag:
        # the poll loop reads it on every pass)

    def handle(self, link: GcsLink, req: object) -> None:
        """One request of these services (a Command: MAV_CMD_PREFLIGHT_STORAGE or a telemetry command)."""
        if isinstance(req, Command):
            if req.command == MAV_CMD_PREFLIGHT_STORAGE:
                self._param_storage(link, req)
            else:
                self._telemetry_command(link, req)
        elif isinstance(req, ParamRequest):
            self._param(link, req)
        elif isinstance(req, FtpRequest):
            peer = (req.addr, req.src_system, req.src_component)
            for payload in self.ftp[link.name].handle(req.payload, peer):
                self._ftp_send(link, payload, peer)
            self.ftp_active = any(server.active for server in self.ftp.values())
        elif isinstance(req, TimeRequest):
            self._time_request(link, req)
        elif isinstance(req, SetupSigning):
            self._setup_signing(req)

    def ftp_pump(self, now: float) -> float:
        """Send the FTP bursts due at wall time ``now``; the seconds until the next call is useful."""
        wait = math.inf
        for link in self.links:
            payloads, peer, due = self.ftp[link.name].pump(now)
            for payload in payloads:
                self._ftp_send(link, payload, peer)
            wait = min(wait, due)
        self.ftp_active = any(server.active for server in self.ftp.values())
        return wait

    def ftp_counters(self) -> dict[str, int]:
        """MAVLink FTP requests, NAKs and resent replies (both links)."""
        servers = self.ftp.values()
        return {"ftp_requests": sum(s.requests for s in servers), "ftp_naks": sum(s.naks for s in servers),
                "ftp_resends": sum(s.resends for s in servers)}

    def close(self) -> None:
        for server in self.ftp.values():
            server.close()
        self.ftp_active = False

    @staticmethod
    def _ftp_send(link: GcsLink, payload: bytes, peer: tuple[Address, int, int]) -> None:
        addr, sysid, compid = peer
        link.udp.sendto(ftp.encode(link.outbox.encoder, payload, sysid, compid), addr)

    def exposure_warning(self) -> str | None:
        """The warning for GCS/API links reachable from beyond this machine without signing (None if not)."""
        if self.signing is not None:
            return None
        exposed = [f"{link.name} {link.udp.local[0]}:{link.udp.local[1]}" for link in self.links
                   if not is_loopback(link.udp.local)]
        if not exposed:
            return None
        return ("WARNING: " + ", ".join(exposed) + " open beyond this machine without signing: anyone who "
                "reaches them can fly the vehicle (--signing-key)")

    def warn_exposed(self) -> None:
        if self.exposure_warning() is not None:
            self.out.statustext(MAV_SEVERITY_CRITICAL, "links open to the network unsigned")

    def _setup_signing(self, req: SetupSigning) -> None:
        """SETUP_SIGNING, as ArduPilot and PX4 handle it (the new key on every link at once; an all-zero key with
        time stamp 0 turns signing off), accepted only from this machine (the references trust their USB link
        for it) and, on a signed vehicle, only signed with the current key; refusals in a STATUSTEXT."""
        reason = None
        if not req.verified:
            reason = "SETUP_SIGNING refused: not signed with our key"
        elif not self.setup_signing_enabled:
            reason = "SETUP_SIGNING refused: disabled on this vehicle"
        elif not is_loopback(req.addr):
            reason = "SETUP_SIGNING refused: only from this machine"
        elif len(req.secret_key) != 32:
            reason = "SETUP_SIGNING refused: key is not 32 bytes"
        if reason is not None:
            self.setup_signing_refused += 1
            self.out.refusal(reason)
            return
        if not any(req.secret_key) and req.initial_timestamp == 0:
            self.signing = None
            for link in self.links:
                link.set_signing(None)
            self.out.notify(MAV_SEVERITY_WARNING, "signing disabled (SETUP_SIGNING)", "signing")
            self.warn_exposed()
            return
        if self.signing is None:
            self.signing = VehicleSigning(req.secret_key)
            for i, link in enumerate(self.links):
                link.set_signing(self.signing.link(i))
        self.signing.set_key(req.secret_key, req.initial_timestamp)
        self.out.notify(MAV_SEVERITY_INFO, "signing key set (SETUP_SIGNING)", "signing")  # never the key itself

    def _telemetry_command(self, link: GcsLink, req: Command) -> None:
        """SET_MESSAGE_INTERVAL (this link's stream), REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES: the ACK,
        then the message (as PX4)."""
        streams = self.streams[link.name]
        p = req.params
        msg_id = round(p[0]) if math.isfinite(p[0]) and 0 <= p[0] < 1 << 24 else -1
        reply = b""
        text = None
        if req.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            interval = p[1] if len(p) > 1 and math.isfinite(p[1]) else math.nan
            if interval != interval:
                result, text = MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: interval is not a number"
            elif streams.set_interval(msg_id, -1 if interval < 0 else round(interval)):
                result = MAV_RESULT_ACCEPTED
                self._reset_due()
            else:
                result, text = MAV_RESULT_UNSUPPORTED, f"SET_MESSAGE_INTERVAL: no stream of message {msg_id}"
        else:
            if req.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                msg_id = tm.AUTOPILOT_VERSION
            elif req.command == MAV_CMD_REQUEST_PROTOCOL_VERSION:
                msg_id = sm.PROTOCOL_VERSION
            v = self.vehicle
            enc = link.outbox.encoder
            if msg_id == sm.PROTOCOL_VERSION:
                reply = sm.protocol_version(enc)
            elif msg_id == sm.AVAILABLE_MODES:  # param2: the mode's index from 1, 0 every mode
                index = round(p[1]) if len(p) > 1 and math.isfinite(p[1]) else -1
                reply = sm.available_modes(enc, index)
                if not reply:
                    text = f"AVAILABLE_MODES: no mode index {index} (1..{len(sm.MODES)}, 0 all)"
            elif msg_id == sm.AVAILABLE_MODES_MONITOR:
                reply = sm.available_modes_monitor(enc)
            elif msg_id == COMPONENT_METADATA:
                reply = self.metadata.component_metadata(enc, time_boot_ms(v.t_now))
            elif msg_id in (tm.AUTOPILOT_VERSION, tm.CURRENT_MODE) or (v.st is not None
                                                                       and streams.streamable(msg_id)):
                reply = stream_frame(v.status(), link, msg_id, links=self.links)
            if text:
                result = MAV_RESULT_DENIED
            elif reply:
                result = MAV_RESULT_ACCEPTED
            elif streams.streamable(msg_id):
                result, text = MAV_RESULT_TEMPORARILY_REJECTED, f"message {msg_id} not available yet"
            else:
                result, text = MAV_RESULT_UNSUPPORTED, f"REQUEST_MESSAGE: message {msg_id} not supported"
        link.send(link.outbox.command_ack(req.command, result, req.src_system, req.src_component))
        if reply:
            link.send(reply)
        if text:
            self.out.refusal(text, command=req.command)

    def _time_request(self, link: GcsLink, req: TimeRequest) -> None:
        """TIMESYNC requests (tc1 = 0) get tc1 = our time in ns (simulated, PX4's clock in lockstep); PING
        requests (target 0) are echoed to their sender."""
        if req.msg_id == MSG_ID_PING:
            if req.target_system == 0:
                link.udp.sendto(link.outbox.ping(req.a, req.b, req.src_system, req.src_component), req.addr)
        elif req.a == 0:
            link.udp.sendto(link.outbox.timesync(self.vehicle.t_now * 1000, req.b), req.addr)

    # ---- parameters (fc.params) ----------------------------------------------------------------------------
    def _param(self, link: GcsLink, req: ParamRequest) -> None:
        server = self.param_server
        if req.msg_id == MSG_ID_PARAM_REQUEST_LIST:
            server.request_list(link)
            return
        if req.msg_id == MSG_ID_PARAM_REQUEST_READ:
            out = server.read(link, req.param_id, req.param_index)
        else:
            out = server.set(self.links, req.param_id, req.param_value, req.param_type,
                             armed=self.vehicle.commander.armed)
        if out.text:
            self.out.refusal(out.text, param=req.param_id)
        if out.changed:
            self.params_changed(out.changed)

    def _param_storage(self, link: GcsLink, req: Command) -> None:
        out = storage_command(self.param_store, req.params[0], load_path=self.params_path,
                              save_path=self.params_save, armed=self.vehicle.commander.armed)
        link.send(link.outbox.command_ack(req.command, out.result, req.src_system, req.src_component))
        if out.text:
            ok = out.result == MAV_RESULT_ACCEPTED
            self.out.notify(MAV_SEVERITY_INFO if ok else MAV_SEVERITY_WARNING, out.text, "param_storage")
        if out.changed:
            self.params_changed(out.changed)
            indexes = [i for i in map(self.param_store.index_of, out.changed) if i is not None]
            for each in self.links:  # every GCS learns the new values
                self.param_server.queue(each, indexes)

    def params_changed(self, names: Sequence[str]) -> None:
        """Accepted parameter changes: the core (cascade, commander's parameters) reads them at once."""
        v = self.vehicle
        v.params_changed(names)
        self.out.emit(v.take_replies())
