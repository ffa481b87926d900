"""The embedded bus's wire: a loopback TCP relay and the python-can interface that joins it.

A CAN bus is a broadcast medium: every frame a node sends reaches every other node, unchanged and
in order. The relay gives processes on one machine exactly that: each client connects to a
server on 127.0.0.1, each frame is one fixed-size record, and the server forwards the bytes a
client sends to every other client (never back to the sender, as python-can's buses do by
default). TCP makes it lossless and ordered; since records have a fixed size the server forwards
whole chunks without parsing them, so its cost is per socket read, not per frame.

Record (24 bytes, little endian): timestamp (float64, the sender's `time.time()`), arbitration ID
(uint32), flags (uint8: extended, remote, error), DLC (uint8), 2 pad bytes, 8 data bytes. Classic
CAN only (no CAN FD). The python-can interface is registered as ``embedded``:

    can.Bus(interface="embedded", channel="127.0.0.1:54701")

A client whose receive buffer in the server grows past `MAX_BACKLOG` bytes (a process that
stopped reading) is disconnected, with a line on the server's stderr, rather than stalling the bus.
"""

from __future__ import annotations

import select
import selectors
import socket
import struct
import sys
import time

import can

RECORD = struct.Struct("<dIBB2x8s")
RECORD_SIZE = RECORD.size            # 24
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR = 1, 2, 4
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
        super().__init__(channel=channel, **kwargs)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd or len(msg.data) > 8:
            raise can.CanOperationError("the embedded bus carries classic CAN frames (at most 8 bytes)")
        flags = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
                 | (FLAG_ERROR if msg.is_error_frame else 0))
        record = RECORD.pack(time.time(), msg.arbitration_id, flags, msg.dlc, bytes(msg.data))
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

    def _recv_internal(self, timeout: float | None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while len(self.buffer) - self.offset < RECORD_SIZE:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not self._fill(left) and left is not None and time.monotonic() >= deadline:
                return None, False
        stamp, frame_id, flags, dlc, data = RECORD.unpack_from(self.buffer, self.offset)
        self.offset += RECORD_SIZE
        msg = can.Message(timestamp=stamp, arbitration_id=frame_id, is_extended_id=bool(flags & FLAG_EXTENDED),
                          is_remote_frame=bool(flags & FLAG_REMOTE), is_error_frame=bool(flags & FLAG_ERROR),
                          dlc=dlc, data=data[:dlc] if not flags & FLAG_REMOTE else None,
                          check=False)
        return msg, False

    def shutdown(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.sock.close()
            except OSError:
                pass
        super().shutdown()


class RelayServer:
    """The hub: forwards every client's records to every other client. Single thread, selectors."""

    def __init__(self, port: int = 0):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((LOOPBACK, port))
        self.listener.listen(16)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.listener, selectors.EVENT_READ, None)
        self.clients: dict[socket.socket, dict] = {}
        self.frames = 0
        self.running = True

    def _accept(self) -> None:
        conn, _ = self.listener.accept()
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.clients[conn] = {"pending": bytearray(), "partial": bytearray()}
        self.selector.register(conn, selectors.EVENT_READ, "client")

    def _drop(self, conn: socket.socket, why: str | None = None) -> None:
        if why:
            print(f"embedded bus: client dropped: {why}", file=sys.stderr, flush=True)
        self.clients.pop(conn, None)
        try:
            self.selector.unregister(conn)
        except (KeyError, ValueError):
            pass
        conn.close()

    def _flush(self, conn: socket.socket) -> None:
        state = self.clients.get(conn)
        if state is None:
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
        data = state["partial"] + chunk if state["partial"] else chunk
        whole = len(data) - len(data) % RECORD_SIZE
        state["partial"] = bytearray(data[whole:])
        if not whole:
            return
        block = bytes(data[:whole]) if whole != len(data) or not isinstance(data, bytes) else data
        self.frames += whole // RECORD_SIZE
        for other, other_state in list(self.clients.items()):
            if other is conn:
                continue
            pending = other_state["pending"]
            if len(pending) > MAX_BACKLOG:
                self._drop(other, f"it stopped reading ({len(pending) // RECORD_SIZE} frames queued)")
                continue
            if pending:
                pending += block
                continue
            try:
                sent = other.send(block)
            except BlockingIOError:
                sent = 0
            except OSError:
                self._drop(other)
                continue
            if sent < len(block):
                pending += block[sent:]
                self.selector.modify(other, selectors.EVENT_READ | selectors.EVENT_WRITE, "client")

    def serve_forever(self) -> None:
        while self.running:
            for key, events in self.selector.select(timeout=0.2):
                if key.data is None:
                    self._accept()
                    continue
                conn = key.fileobj
                if events & selectors.EVENT_WRITE:
                    self._flush(conn)
                if events & selectors.EVENT_READ and conn in self.clients:
                    self._read(conn)

    def close(self) -> None:
        for conn in list(self.clients):
            self._drop(conn)
        self.selector.close()
        self.listener.close()
