"""The embedded bus's wire: a loopback TCP relay and the python-can interface that joins it.

A CAN bus is a broadcast medium: every frame a node sends reaches every other node, unchanged and
in order. The relay gives processes on one machine exactly that: each client connects to a
server on 127.0.0.1, each frame is one fixed-size record, and the server forwards the bytes a
client sends to every other client (never back to the sender, as python-can's buses do by
default). TCP makes it lossless and ordered; since records have a fixed size the server forwards
whole chunks without parsing them, so its cost is per socket read, not per frame.

The record is `isg_hil.bus.wire.RECORD` (24 bytes). Classic CAN only (no CAN FD). The python-can
interface is registered as ``embedded``:

    can.Bus(interface="embedded", channel="127.0.0.1:54701")

A client whose receive buffer in the server grows past `MAX_BACKLOG` bytes (a process that
stopped reading) is disconnected, with a line on the server's stderr, rather than stalling the bus.
"""

from __future__ import annotations

import select
import selectors
import socket
import sys
import time

import can

from isg_hil.bus import socketcand
from isg_hil.bus.wire import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, RECORD, RECORD_SIZE
LOOPBACK = "127.0.0.1"
MAX_BACKLOG = 64 * 1024 * 1024
READ_CHUNK = 256 * 1024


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


class RelayBus(can.BusABC):
    """python-can interface ``embedded``: one client of the relay."""

    def __init__(self, channel: str = f"{LOOPBACK}:54701", connect_timeout: float = 5.0, **kwargs):
        host, port = parse_channel(channel)
        try:
            self.sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as exc:
            raise can.CanInitializationError(f"no embedded bus at {host}:{port}: {exc.strerror or exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.buffer = bytearray()
        self.offset = 0
        self.channel_info = f"embedded bus {host}:{port}"
        self.closed = False
        self.wanted = None                    # [(can_id, mask, extended or None)] of the filters, or all
        super().__init__(channel=channel, **kwargs)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._write(_record(msg), timeout)

    def send_batch(self, msgs, timeout: float | None = None) -> None:
        """Send these frames in this order in one write: what one `send` each would put on the bus,
        for one read of the relay and one wake of each receiver instead of one per frame."""
        self._write(b"".join(_record(msg) for msg in msgs), timeout)

    def _write(self, record: bytes, timeout: float | None) -> None:
        view = memoryview(record)
        deadline = None if timeout is None else time.monotonic() + timeout
        while view:
            try:
                sent = self.sock.send(view)
                view = view[sent:]
            except BlockingIOError:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise can.CanOperationError("embedded bus: send timed out") from None
                select.select([], [self.sock], [], left)
            except OSError as exc:
                raise can.CanOperationError(f"embedded bus: {exc.strerror or exc}") from None

    def _fill(self, timeout: float | None) -> bool:
        """Read what the socket has (waiting up to `timeout`); False if nothing came."""
        while True:
            try:
                chunk = self.sock.recv(READ_CHUNK)
            except BlockingIOError:
                if timeout == 0.0:
                    return False
                readable, _, _ = select.select([self.sock], [], [], timeout)
                if not readable:
                    return False
                timeout = 0.0
                continue
            except OSError as exc:
                raise can.CanOperationError(f"embedded bus: {exc.strerror or exc}") from None
            if not chunk:
                raise can.CanOperationError("embedded bus: the server closed the connection")
            if self.offset:
                del self.buffer[:self.offset]
                self.offset = 0
            self.buffer += chunk
            return True

    def _apply_filters(self, filters) -> None:
        """python-can's filters, applied here to each record before a Message is made of it (a
        tester that wants one ID of a busy bus then pays per frame a struct unpack, not a Message)."""
        self.wanted = None if not filters else [(f["can_id"] & f["can_mask"], f["can_mask"], f.get("extended"))
                                                for f in filters]

    def _wanted(self, frame_id: int, flags: int) -> bool:
        extended = bool(flags & FLAG_EXTENDED)
        return any(frame_id & mask == can_id and (ext is None or ext == extended) for can_id, mask, ext in self.wanted)

    def _recv_internal(self, timeout: float | None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while len(self.buffer) - self.offset < RECORD_SIZE:
                left = None if deadline is None else max(0.0, deadline - time.monotonic())
                if not self._fill(left) and left is not None and time.monotonic() >= deadline:
                    return None, True
            stamp, frame_id, flags, dlc, data = RECORD.unpack_from(self.buffer, self.offset)
            self.offset += RECORD_SIZE
            if self.wanted is None or self._wanted(frame_id, flags):
                break
        msg = can.Message(timestamp=stamp, arbitration_id=frame_id, is_extended_id=bool(flags & FLAG_EXTENDED),
                          is_remote_frame=bool(flags & FLAG_REMOTE), is_error_frame=bool(flags & FLAG_ERROR),
                          dlc=dlc, data=data[:dlc] if not flags & FLAG_REMOTE else None,
                          check=False)
        return msg, True

    def shutdown(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.close()
            except OSError:
                pass
        super().shutdown()


def _record(msg: can.Message) -> bytes:
    if msg.is_fd or len(msg.data) > 8:
        raise can.CanOperationError("the embedded bus carries classic CAN frames (at most 8 bytes)")
    flags = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
             | (FLAG_ERROR if msg.is_error_frame else 0))
    return RECORD.pack(time.time(), msg.arbitration_id, flags, msg.dlc, bytes(msg.data))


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
        self.socketcand_listener = None if socketcand_port is None else self._listen(socketcand_port, "socketcand")
        self.socketcand_port = None if self.socketcand_listener is None else self.socketcand_listener.getsockname()[1]
        self.socketcand_bus = socketcand_bus
        self.clients: dict[socket.socket, dict] = {}
        self.frames = 0
        self.malformed = 0
        self.holding: set[socket.socket] = set()     # socketcand clients whose frames have not started
        self.running = True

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

    def _accept(self, listener: socket.socket, kind: str) -> None:
        conn, _ = listener.accept()
        conn.setblocking(False)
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
            chunk = conn.recv(READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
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
        if self.socketcand_listener is not None:
            self.socketcand_listener.close()
