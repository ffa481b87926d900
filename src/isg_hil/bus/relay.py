"""The embedded bus's wire: a loopback relay and the python-can interface that joins it.

A CAN bus is a broadcast medium: every frame a node sends reaches every other node, unchanged and
in order. The relay gives processes on one machine exactly that: each client connects to a
server on 127.0.0.1, each frame is one fixed-size record, and the server forwards the bytes a
client sends to every other client (never back to the sender, as python-can's buses do by
default). TCP makes it lossless and ordered; since records have a fixed size the server forwards
whole chunks without parsing them, so its cost is per socket read, not per frame.

The record is `isg_hil.bus.wire.RECORD` (24 bytes). Classic CAN only (no CAN FD). The python-can
interface that joins it is `isg_hil.bus.relay_client.RelayBus`, registered as ``embedded``:

    can.Bus(interface="embedded", channel="127.0.0.1:54701")

The server does not import python-can, so that the relay process does not pay for loading it.

On Linux the server also listens on an abstract Unix socket named after its TCP port
(`local_name`), and a client of 127.0.0.1 joins through it when it is there: the same byte stream
without the TCP/IP stack, a third less CPU per read and per write for the bench's processes, which
read and write about a hundred times a second each (BENCHMARKS.md). Abstract names live in the
network namespace and vanish with the process; nothing is written to the file system.

A client whose receive buffer in the server grows past `MAX_BACKLOG` bytes (a process that
stopped reading) is disconnected, with a line on the server's stderr, rather than stalling the bus.
"""

from __future__ import annotations

import selectors
import socket
import sys
import time

from isg_hil.bus import socketcand
from isg_hil.bus.wire import RECORD_SIZE

LOOPBACK = "127.0.0.1"
MAX_BACKLOG = 64 * 1024 * 1024
READ_CHUNK = 256 * 1024


def local_name(port: int) -> bytes:
    """The abstract Unix socket (Linux) beside the relay on TCP port `port`."""
    return f"\0isg-hil-embedded-{port}".encode()


def parse_channel(channel: str) -> tuple[str, int]:
    """'127.0.0.1:PORT' (a leading 'tcp://' is accepted) -> (host, port); loopback only."""
    text = str(channel)
    text = text[len("tcp://"):] if text.startswith("tcp://") else text
    host, sep, port = text.rstrip("/").rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"embedded bus channel must be 127.0.0.1:PORT, got {channel!r}")
    if host not in (LOOPBACK, "localhost"):
        raise ValueError(f"the embedded bus is loopback-only: channel host must be 127.0.0.1, got {host!r}")
    return LOOPBACK, int(port)


class RelayServer:
    """The hub: forwards every client's frames to every other client. Single thread, selectors.

    Native clients (`RelayBus`) connect to `port` and exchange records; socketcand clients connect
    to `socketcand_port` (if one is asked for) and speak `isg_hil.bus.socketcand`'s text. Both kinds
    see every frame in the order the relay read it. A socketcand client's frames start
    `JOIN_HOLD_S` after the `< ok >` to its `< rawmode >`, queued meanwhile (none lost): python-can's
    client reads that `< ok >` with one `recv` and fails if frames arrive in the same read."""

    JOIN_HOLD_S = 0.1

    def __init__(self, port: int = 0, socketcand_port: int | None = None,
                 socketcand_bus: str = socketcand.DEFAULT_BUS_NAME):
        self.selector = selectors.DefaultSelector()
        self.listener = self._listen(port, "native")
        self.port = self.listener.getsockname()[1]
        self.local_listener = self._listen_local(self.port)
        self.socketcand_listener = None if socketcand_port is None else self._listen(socketcand_port, "socketcand")
        self.socketcand_port = None if self.socketcand_listener is None else self.socketcand_listener.getsockname()[1]
        self.socketcand_bus = socketcand_bus
        self.clients: dict[socket.socket, dict] = {}
        self.frames = 0
        self.malformed = 0
        self.holding: set[socket.socket] = set()     # socketcand clients whose frames have not started
        self.running = True
        self.chunk = memoryview(bytearray(READ_CHUNK))  # every read lands here (`recv(READ_CHUNK)` would
                                                        # allocate and give back 256 KiB per read)

    def _listen(self, port: int, kind: str) -> socket.socket:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((LOOPBACK, port))
        except OSError:
            listener.close()
            raise
        listener.listen(16)
        listener.setblocking(False)
        self.selector.register(listener, selectors.EVENT_READ, kind)
        return listener

    def _listen_local(self, port: int) -> socket.socket | None:
        """The native clients' Unix socket beside TCP port `port`, where the platform has abstract
        names (Linux); None elsewhere or when it cannot be bound (clients then use TCP)."""
        if not sys.platform.startswith("linux"):
            return None
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            listener.bind(local_name(port))
        except OSError:
            listener.close()
            return None
        listener.listen(16)
        listener.setblocking(False)
        self.selector.register(listener, selectors.EVENT_READ, "native")
        return listener

    def _accept(self, listener: socket.socket, kind: str) -> None:
        conn, _ = listener.accept()
        conn.setblocking(False)
        if conn.family != socket.AF_UNIX:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        session = socketcand.Session(self.socketcand_bus) if kind == "socketcand" else None
        self.clients[conn] = {"pending": bytearray(), "partial": bytearray(), "session": session, "held_until": None}
        self.selector.register(conn, selectors.EVENT_READ, "client")
        if session is not None:
            self._queue(conn, socketcand.HELLO)

    def _drop(self, conn: socket.socket, why: str | None = None) -> None:
        if why:
            print(f"embedded bus: client dropped: {why}", file=sys.stderr, flush=True)
        state = self.clients.pop(conn, None)
        self.holding.discard(conn)
        if state is not None and state["session"] is not None:
            self.malformed += state["session"].malformed
        try:
            self.selector.unregister(conn)
        except (KeyError, ValueError):
            pass
        conn.close()

    def _flush(self, conn: socket.socket) -> None:
        state = self.clients.get(conn)
        if state is None or state["held_until"] is not None:
            return
        pending = state["pending"]
        try:
            sent = conn.send(pending)
            del pending[:sent]
        except BlockingIOError:
            pass
        except OSError:
            self._drop(conn)
            return
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if pending else 0)
        self.selector.modify(conn, events, "client")

    def _queue(self, conn: socket.socket, data: bytes) -> None:
        """Send `data` to one client now, or queue it behind what it has not taken yet."""
        state = self.clients[conn]
        pending = state["pending"]
        if len(pending) > MAX_BACKLOG:
            self._drop(conn, f"it stopped reading ({len(pending) // RECORD_SIZE} frames queued)")
            return
        if pending or state["held_until"] is not None:
            pending += data
            return
        try:
            sent = conn.send(data)
        except BlockingIOError:
            sent = 0
        except OSError:
            self._drop(conn)
            return
        if sent < len(data):
            pending += data[sent:]
            self.selector.modify(conn, selectors.EVENT_READ | selectors.EVENT_WRITE, "client")

    def _broadcast(self, block: bytes, sender: socket.socket) -> None:
        """Every frame of `block` (records) to every client but its sender, in each one's form."""
        self.frames += len(block) // RECORD_SIZE
        text = None
        for other, other_state in list(self.clients.items()):
            if other is sender:
                continue
            session = other_state["session"]
            if session is None:
                self._queue(other, block)
            elif session.receives_frames:
                text = socketcand.frame_text(block) if text is None else text
                if text:
                    self._queue(other, text)

    def _read(self, conn: socket.socket) -> None:
        try:
            size = conn.recv_into(self.chunk)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            size = 0
        chunk = bytes(self.chunk[:size])
        if not chunk:
            self._drop(conn)
            return
        state = self.clients[conn]
        session = state["session"]
        if session is not None:
            was_raw = session.receives_frames
            replies, records = session.feed(chunk)
            if replies:
                self._queue(conn, replies)
            if session.state == socketcand.CLOSED:
                self._flush(conn)
                self._drop(conn)
                return
            if session.receives_frames and not was_raw:
                state["held_until"] = time.monotonic() + self.JOIN_HOLD_S
                self.holding.add(conn)
            if records:
                self._broadcast(records, conn)
            return
        data = state["partial"] + chunk if state["partial"] else chunk
        whole = len(data) - len(data) % RECORD_SIZE
        state["partial"] = bytearray(data[whole:])
        if whole:
            self._broadcast(bytes(data[:whole]) if whole != len(data) or not isinstance(data, bytes) else data, conn)

    def _release_held(self) -> float:
        """Start the frames of socketcand clients whose hold has passed; seconds to the next one."""
        now, wait = time.monotonic(), 0.2
        for conn in list(self.holding):
            state = self.clients[conn]
            until = state["held_until"]
            if until <= now:
                state["held_until"] = None
                self.holding.discard(conn)
                self._flush(conn)
            else:
                wait = min(wait, until - now)
        return wait

    def serve_forever(self) -> None:
        while self.running:
            for key, events in self.selector.select(timeout=self._release_held()):
                if key.data != "client":
                    self._accept(key.fileobj, key.data)
                    continue
                conn = key.fileobj
                if events & selectors.EVENT_WRITE:
                    self._flush(conn)
                if events & selectors.EVENT_READ and conn in self.clients:
                    self._read(conn)

    def close(self) -> None:
        for conn in list(self.clients):
            self._drop(conn)
        if self.malformed:
            print(f"embedded bus: socketcand clients sent {self.malformed} malformed < send > command(s), "
                  "dropped as socketcand drops them", file=sys.stderr, flush=True)
        self.selector.close()
        self.listener.close()
        for listener in (self.local_listener, self.socketcand_listener):
            if listener is not None:
                listener.close()
