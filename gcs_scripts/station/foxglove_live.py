"""The live Foxglove view: foxglove-sdk's WebSocket server fed by the vehicles' log-writer children.

``sitl up --foxglove [PORT]`` (and the ``sitl_vehicle`` fixture with ``foxglove=True``) starts a
:class:`LiveServer`: foxglove-sdk's WebSocket server (``foxglove.start_server``, protocol
``foxglove.websocket.v1``; Foxglove connects to ``ws://HOST:PORT``) and a UDP ingest socket on loopback. Each
vehicle's processes are started with ``SITL_FOXGLOVE_LIVE=127.0.0.1:INGEST`` (and ``SITL_FOXGLOVE_PREFIX``),
which only their log-writer children read: the children, on the other CPU and niced, derive the same Foxglove
channels they write into the logs (``sitl_common.foxglove_out``) at the live rates (50 Hz poses, 10 Hz scenes)
and send each message as a datagram; the server publishes it on the channel of its topic, created on first
sight, with the SDK's schema of that name. The lockstep processes do nothing more than with logs on. A lost
datagram is a lost frame of the view, nothing else.

Topics: vehicle 0 uses the log files' names (``/sim/tf``, ``/fc/scene``, ...; frames ``body``,
``body_measured``), so the layout in docs/ works live as on a file; vehicle i > 0 prefixes ``/vehicleI`` to
topics and ``vehicleI/`` to frames.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
from typing import Any

import foxglove

from sitl_common import foxglove_out

DEFAULT_PORT = 8765


def vehicle_prefix(instance: int) -> str:
    """The topic/frame prefix of vehicle ``instance`` on the live server ("" for vehicle 0)."""
    return "" if instance == 0 else f"vehicle{instance}"


class LiveServer:
    """foxglove-sdk's WebSocket server on ``host:port`` (0: a free port, see ``.port``) publishing what the
    writer children send to ``.ingest_address``. ``close()`` stops both."""

    def __init__(self, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT) -> None:
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name="quad-eso-sitl", host=host, port=port, context=self.context)
        self.port = self.server.port
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._sock.bind(("127.0.0.1", 0))
        self.ingest_address = f"127.0.0.1:{self._sock.getsockname()[1]}"
        self._channels: dict[str, Any] = {}
        self.received = 0
        self.malformed = 0
        self._counted = threading.Condition()
        self._stop_r, self._stop_w = socket.socketpair()
        self._thread = threading.Thread(target=self._pump, name="foxglove-live", daemon=True)
        self._thread.start()

    def env(self, instance: int) -> dict[str, str]:
        """The environment that makes vehicle ``instance``'s writer children feed this server."""
        return {foxglove_out.LIVE_ENV: self.ingest_address, foxglove_out.LIVE_PREFIX_ENV: vehicle_prefix(instance)}

    def _channel(self, topic: str, schema_name: str) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            encoding, data, message_encoding = foxglove_out.schema_for(schema_name)
            channel = foxglove.Channel(topic, schema=foxglove.Schema(name=schema_name, encoding=encoding, data=data),
                                       message_encoding=message_encoding, context=self.context)
            self._channels[topic] = channel
        return channel

    def _pump(self) -> None:
        sock, stop = self._sock, self._stop_r
        while True:
            ready, _, _ = select.select([sock, stop], [], [])
            if stop in ready:
                return
            try:
                datagram = sock.recv(65536)
            except OSError:
                continue
            try:
                topic, schema_name, t_ns, data = foxglove_out.unpack_live(datagram)
                channel = self._channel(topic, schema_name)
            except (ValueError, KeyError, AttributeError, UnicodeDecodeError):
                with self._counted:
                    self.malformed += 1
                    self._counted.notify_all()
                continue
            channel.log(data, log_time=t_ns)
            with self._counted:
                self.received += 1
                self._counted.notify_all()

    def wait_for(self, predicate: Any, timeout_s: float) -> bool:
        """Wait until ``predicate()`` (of ``received``/``malformed``) holds; False after ``timeout_s``."""
        with self._counted:
            return self._counted.wait_for(predicate, timeout=timeout_s)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._stop_w.send(b"x")
        self._thread.join(timeout=5.0)
        self.server.stop()
        for s in (self._sock, self._stop_r, self._stop_w):
            s.close()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
