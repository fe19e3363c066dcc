"""The live view's server: topics over the Foxglove WebSocket protocol (the ``foxglove-sdk`` package).

:class:`LiveServer` listens on ``127.0.0.1`` unless another address is named, and takes topics
as the file writer does (:meth:`write_topic`: columns, frame_id, strings, log times), so the
stages' own writers (:class:`armtrack.pipeline.kinematics.write.ArmWriter`) publish through it
unchanged. Each topic is a channel with the ``ros2msg`` schema the files embed and CDR
payloads (:mod:`armtrack.pipeline.live.encode`), so one Foxglove layout serves files and the
live view. A topic no client subscribes to is not encoded (the cost follows what is watched).

A slow client never holds anything up: the SDK keeps at most ``backlog`` messages queued per
client and drops that client's oldest when more come (``message_backlog_size``); publishing
returns at once whether anyone listens or not. Nothing read from the wire is acted on: the
server offers no services, parameters or client publishing.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

from armtrack.errors import ArmtrackError
from armtrack.formats.mcap.ros2msg import normalize_type_name
from armtrack.formats.mcap.schemas import schema_text
from armtrack.pipeline.live.encode import TopicEncoder

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: messages queued per client before its oldest are dropped (the SDK's message_backlog_size):
#: about 2 s of the arm's topics at 200 Hz
BACKLOG = 4096
#: s between repeats of a latched topic (/tf_static), for the clients that come later
LATCH_INTERVAL_S = 1.0
#: topics a client that connects late needs again: published once, repeated
LATCHED = ("/tf_static",)
#: s the server is given to close its connections at the end
STOP_S = 2.0
INSTALL = "the live view needs foxglove-sdk: pip install 'armtrack[live]'"


def foxglove_sdk():
    """The foxglove package, or the error that says how to get it."""
    try:
        import foxglove
    except ImportError:
        raise ArmtrackError(INSTALL) from None
    return foxglove


class LiveServer:
    """A Foxglove WebSocket server on ``host``:``port`` (0: a free port), its channels declared
    (or made as topics first come). ``say(text)``: where :meth:`announce` tells the address
    (stderr by default)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, backlog: int = BACKLOG,
                 name: str = "armtrack", say=None):
        foxglove = foxglove_sdk()
        if not 0 <= int(port) <= 65535:
            raise ArmtrackError(f"--live-port must be 0-65535, not {port}")
        self._foxglove = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=int(port), context=self.context,
                                                message_backlog_size=backlog)
        except RuntimeError as e:
            why = str(e).removeprefix("FoxgloveError: ")
            hint = ("another program (or another armtrack) listens there: give another --live-port, or 0 for "
                    "any free one") if "in use" in why else "check --live-host (an address of this machine)"
            raise ArmtrackError(f"the live view cannot listen on {host}:{port} ({why}); {hint}") from None
        self.host, self.port = host, self.server.port
        self.encoder = TopicEncoder()
        self.channels: dict[str, object] = {}
        self.latched: dict[str, tuple[bytes, int]] = {}
        self._latched_at = time.monotonic()
        self.published = 0
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))

    def announce(self) -> None:
        """Tell where the view is, once its topics are declared (:meth:`declare`)."""
        self.say(f"live view: ws://{self.address} (Foxglove: Open connection > Foxglove WebSocket)")

    @property
    def address(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"

    def declare(self, topic: str, type_name: str) -> None:
        """Make the topic's channel now, before any client connects: a channel made while one is
        connected is advertised to it before the SDK takes subscriptions to it (foxglove-sdk
        0.30 answers a subscription that comes in between with "Unknown channel ID")."""
        self._channel(topic, normalize_type_name(type_name))

    def _channel(self, topic: str, type_name: str):
        ch = self.channels.get(topic)
        if ch is None:
            schema = self._foxglove.Schema(name=type_name, encoding="ros2msg", data=schema_text(type_name).encode())
            ch = self.channels[topic] = self._foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                              context=self.context)
        return ch

    def watched(self, topic: str) -> bool:
        """Whether a client subscribes to the topic now (what nobody watches need not be made)."""
        ch = self.channels.get(topic)
        return ch is not None and ch.has_sinks()

    def write_topic(self, topic: str, type_name: str, columns: dict[str, np.ndarray], *, frame_id: str = "",
                    strings: dict | None = None, log_time: np.ndarray | None = None) -> None:
        """Publish the rows of ``columns`` as messages of ``topic`` (the file writer's arguments);
        ``log_time`` defaults to the header stamps ``t``."""
        channel = self.channels.get(topic)
        if channel is None:
            channel = self._channel(topic, normalize_type_name(type_name))
        if topic not in LATCHED and not channel.has_sinks():
            return  # nobody watches it: not even encoded
        rows = self.encoder.encode(topic, type_name, columns, frame_id, strings)
        stamps = np.asarray(columns["t"] if log_time is None else log_time, np.int64).tolist()
        data, size = rows.tobytes(), rows.shape[1]
        log = channel.base.log  # the SDK takes one message a call; its wrapper's checks skipped
        for i, t in enumerate(stamps):
            log(data[i * size:(i + 1) * size], t, None)
        self.published += len(stamps)
        if topic in LATCHED and len(stamps):
            self.latched[topic] = (data[-size:], stamps[-1])

    def flush_behind(self) -> None:
        """Nothing is held back: each message went out as it was written (the file writer's call)."""

    def tick(self) -> None:
        """The latched topics again, once a :data:`LATCH_INTERVAL_S`, for clients that came since."""
        now = time.monotonic()
        if now - self._latched_at < LATCH_INTERVAL_S:
            return
        self._latched_at = now
        for topic, (payload, t) in self.latched.items():
            self.channels[topic].log(payload, log_time=t)

    def stop(self, timeout_s: float = STOP_S) -> None:
        """Stop serving. A client that stopped reading holds the SDK's stop up until its connection
        times out (about 45 s measured): it is given ``timeout_s``, then left to the process's end."""
        stopping = threading.Thread(target=self.server.stop, name="armtrack-live-stop", daemon=True)
        stopping.start()
        stopping.join(timeout_s)
