"""A live Foxglove view: the recorder's channels served over the Foxglove WebSocket protocol.

:class:`LiveView` is a recorder tap (``McapRecorder(taps=[view])``): every message the recorder
writes to the MCAP, MAVLink and derived alike, is also logged on a ``foxglove-sdk`` channel of
the same topic, schema name, schema and JSON, at the same log time. Foxglove connects to
``ws://HOST:PORT`` (Open connection > Foxglove WebSocket). The server has its own
``foxglove.Context``, so nothing else in the process logs to it.

The scene channels (``/scene/...``) change seldom (the mission and fence are re-sent every 2 s
of receive time), so their last message is latched: it is sent again when a client subscribes,
and a viewer that joins mid-flight draws the mission at once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["DEFAULT_PORT", "LiveView", "RecorderExtras", "recorder_extras"]

DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
LATCHED_PREFIXES = ("/scene/",)  # topics whose last message a new subscriber gets at once


class LiveView:
    """The WebSocket server and one channel per recorded topic.

    Parameters
    ----------
    port : int
        TCP port to listen on (0 = any free one; :attr:`port` tells which).
    host : str
        Address to bind; loopback by default (the link is not authenticated).
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        self.host, self.requested_port = host, port
        self._server: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, tuple[bytes, int]] = {}
        self.logged = 0
        self.resent = 0

    def start(self, channels: Iterable[tuple[str, str, bytes]] = ()) -> LiveView:
        """Start serving; OSError if the port cannot be had (e.g. taken). ``channels`` (topic,
        schema name, schema) are made first, so every client gets them in its first
        advertisement: a channel made while a client connects was refused to its subscription
        ("Unknown channel ID", twice, for ``/scene/mission`` in a run of ``test_square_live``;
        foxglove-sdk advertises a channel to a client before it records it for that client)."""
        import foxglove
        from foxglove.websocket import ServerListener

        view = self

        class _Latch(ServerListener):  # the SDK's listener protocol, other callbacks default
            def on_subscribe(self, client: Any, channel: Any) -> None:
                view.on_subscribe(client, channel)

        self._context = foxglove.Context()
        for topic, schema_name, schema in channels:
            self._channel(topic, schema_name, schema)
        try:
            self._server = foxglove.start_server(name="qball-mpc gcs", host=self.host,
                                                 port=self.requested_port,
                                                 context=self._context, server_listener=_Latch())
        except Exception as exc:  # the SDK's own error type: one clear line instead
            raise OSError(f"live view: cannot serve on {self.host}:{self.requested_port}: "
                          f"{exc}") from exc
        return self

    @property
    def port(self) -> int:
        """The port served on (after :meth:`start`)."""
        if self._server is None:
            raise RuntimeError("LiveView not started")
        return int(self._server.port)

    def __call__(self, topic: str, schema_name: str, schema: bytes, data: bytes,
                 log_time_ns: int) -> None:
        """Recorder tap: log ``data`` on ``topic`` (the channel is made on first use)."""
        ch = self._channels.get(topic) or self._channel(topic, schema_name, schema)
        ch.log(data, log_time=int(log_time_ns))
        self.logged += 1
        if topic.startswith(LATCHED_PREFIXES):
            self._latched[topic] = (data, int(log_time_ns))

    def _channel(self, topic: str, schema_name: str, schema: bytes) -> Any:
        import foxglove

        ch = foxglove.Channel(topic, message_encoding="json", context=self._context,
                              schema=foxglove.Schema(name=schema_name, encoding="jsonschema",
                                                     data=schema))
        self._channels[topic] = ch
        return ch

    def on_subscribe(self, client: Any, channel: Any) -> None:
        """Server listener: a new subscriber of a latched topic gets its last message."""
        last = self._latched.get(channel.topic)
        ch = self._channels.get(channel.topic)
        if last is not None and ch is not None:
            ch.log(last[0], log_time=last[1])
            self.resent += 1

    def stop(self) -> None:
        """Close the channels and stop the server. Idempotent."""
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        if self._server is not None:
            self._server.stop()
            self._server = None

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclasses.dataclass
class RecorderExtras:
    """What a recording adds to :class:`~groundstation.recorder.McapRecorder`: the scene
    deriver and, with ``--live``, the started :class:`LiveView` as a tap."""

    derivers: list[Any]
    taps: list[Any]
    view: LiveView | None = None

    def close(self) -> None:
        """Stop the live view (after the recorder's ``finish``). Idempotent."""
        if self.view is not None:
            self.view.stop()


def recorder_extras(mission_wpl: str | None = None, live_port: int | None = None,
                    say: Callable[[str], None] | None = None) -> RecorderExtras:
    """The scene channels always (mission from ``mission_wpl`` when given) and a live view on
    ``live_port`` when it is not None (0 = any free port); ``say`` gets the address line."""
    from groundstation.scene import SceneDeriver, mission_from_wpl, scene_channels

    derivers: list[Any] = [SceneDeriver(mission_from_wpl(mission_wpl) if mission_wpl else None)]
    if live_port is None:
        return RecorderExtras(derivers, [])
    view = LiveView(live_port).start(scene_channels())
    if say is not None:
        say(f"live: Foxglove WebSocket on ws://{view.host}:{view.port} "
            "(Foxglove: Open connection, Foxglove WebSocket)")
    return RecorderExtras(derivers, [view], view)
