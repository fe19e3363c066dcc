"""A minimal client of the Foxglove WebSocket protocol, as Foxglove itself speaks it, for the live
view's tests and bench: JSON ``serverInfo`` and ``advertise`` from the server, a JSON
``subscribe`` from the client, then binary message frames (opcode 1, uint32 subscription id,
uint64 log time ns, payload). foxglove-sdk 0.30 names the protocol ``foxglove.sdk.v1`` in the
handshake (and refuses ``foxglove.websocket.v1``, the name of the older servers, with HTTP 400);
the client offers both."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import time

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 1


def address_of(proc: subprocess.Popen, timeout: float = 120.0) -> tuple[str, list[str]]:
    """The ws:// address a command prints on stderr (``live view: ws://HOST:PORT ...``), and the
    lines before it."""
    lines = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline().decode()
        if not line:
            raise AssertionError(f"the command ended before it told its address: {lines}")
        lines.append(line)
        m = re.search(r"live view: (ws://\S+)", line)
        if m:
            return m.group(1), lines
    raise AssertionError(f"no address within {timeout} s: {lines}")


class Client:
    """A connection; ``channels``: topic -> the advertised channel (JSON)."""

    def __init__(self, url: str, timeout: float = 30.0):
        from websockets.sync.client import connect

        self._connection = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout, max_size=None)
        self.ws = self._connection.__enter__()
        self.channels: dict[str, dict] = {}
        self.subscribed: dict[int, str] = {}  # subscription id -> topic

    def _control(self, text: str) -> None:
        msg = json.loads(text)
        if msg.get("op") == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch

    def wait_for(self, topics, timeout: float = 60.0) -> None:
        """Read until every topic in ``topics`` is advertised."""
        end = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"not advertised within {timeout} s: {set(topics) - set(self.channels)}")
            msg = self.ws.recv(timeout=left)
            if isinstance(msg, str):
                self._control(msg)

    def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            sid = len(self.subscribed) + 1
            self.subscribed[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, count: int, timeout: float = 60.0):
        """Up to ``count`` messages of the subscribed topics: (topic, log time ns, payload, arrival
        time.time_ns())."""
        from websockets.exceptions import ConnectionClosed

        out = []
        end = time.monotonic() + timeout
        while len(out) < count and time.monotonic() < end:
            try:
                msg = self.ws.recv(timeout=max(0.0, end - time.monotonic()))
            except (TimeoutError, ConnectionClosed):  # the server went away: what came until then
                break
            arrived = time.time_ns()
            if isinstance(msg, str):
                self._control(msg)
            elif msg[0] == MESSAGE_DATA:
                sid, log_time = struct.unpack_from("<IQ", msg, 1)
                out.append((self.subscribed[sid], log_time, bytes(msg[13:]), arrived))
        return out

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
