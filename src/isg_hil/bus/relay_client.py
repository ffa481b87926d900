"""The python-can interface ``embedded``: one client of the loopback relay (`isg_hil.bus.relay`).

    can.Bus(interface="embedded", channel="127.0.0.1:54701")
"""

from __future__ import annotations

import select
import socket
import sys
import time

import can

from isg_hil.bus.relay import LOOPBACK, READ_CHUNK, local_name, parse_channel
from isg_hil.bus.wire import FLAG_EXTENDED, RECORD, RECORD_SIZE, message_of, record_of


def _connect_local(port: int, timeout: float) -> socket.socket | None:
    """The relay's Unix socket beside TCP port `port` (`relay.local_name`, Linux), or None where there
    is none: the client then joins over TCP."""
    if not sys.platform.startswith("linux"):
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout)
    try:
        sock.connect(local_name(port))
    except OSError:
        sock.close()
        return None
    return sock


class RelayBus(can.BusABC):
    """python-can interface ``embedded``: one client of the relay."""

    def __init__(self, channel: str = f"{LOOPBACK}:54701", connect_timeout: float = 5.0, **kwargs):
        host, port = parse_channel(channel)
        self.sock = _connect_local(port, connect_timeout)
        if self.sock is None:
            try:
                self.sock = socket.create_connection((host, port), timeout=connect_timeout)
            except OSError as exc:
                raise can.CanInitializationError(f"no embedded bus at {host}:{port}: {exc.strerror or exc}") from None
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.buffer = bytearray()
        self.offset = 0
        # each read lands here: `recv(READ_CHUNK)` would allocate (and give back) 256 KiB per read,
        # several times the cost of the read itself
        self.chunk = memoryview(bytearray(READ_CHUNK))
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

    def send_payloads(self, frames: list[tuple[int, bytes]]) -> None:
        """Send these (standard ID, payload) data frames in this order in one write, stamped now:
        `send_batch` without a `can.Message` of each (a node's own cyclic frames)."""
        stamp, pack = time.time(), RECORD.pack
        self._write(b"".join(pack(stamp, frame_id, 0, len(data), data) for frame_id, data in frames), None)

    def send_records(self, records: bytes) -> None:
        """Send these `bus.wire` records as they are, in one write: frames a node stamped itself."""
        self._write(records, None)

    def drain(self) -> list[tuple[float, int, int, bytes]]:
        """Every frame the socket holds now, as (timestamp, ID, flags, data) in bus order, without
        waiting and without a `can.Message` of each: what `recv(0.0)` until None would return, for
        a node that reads all its frames at its cycle (the filters apply as in `recv`)."""
        self._read_all_now()
        end = self.offset + (len(self.buffer) - self.offset) // RECORD_SIZE * RECORD_SIZE
        if end == self.offset:
            return []
        with memoryview(self.buffer) as view:          # released before the buffer is resized again
            frames = [(stamp, frame_id, flags, data[:dlc])
                      for stamp, frame_id, flags, dlc, data in RECORD.iter_unpack(view[self.offset:end])
                      if self.wanted is None or self._wanted(frame_id, flags)]
        self.offset = end
        return frames

    def drain_records(self) -> bytes:
        """`drain` as the records themselves (`bus.wire.RECORD`, whole ones only), unparsed: for a
        node that checks and decodes a cycle's frames in one compiled call."""
        if self.wanted is not None:
            return b"".join(RECORD.pack(stamp, frame_id, flags, len(data), data)
                            for stamp, frame_id, flags, data in self.drain())
        if self.offset == len(self.buffer):          # nothing held back: the usual case, one read
            size = self._recv_now()
            if size < READ_CHUNK and size % RECORD_SIZE == 0:
                return bytes(self.chunk[:size])
            self._keep(size)
        self._read_all_now()
        end = self.offset + (len(self.buffer) - self.offset) // RECORD_SIZE * RECORD_SIZE
        records = bytes(self.buffer[self.offset:end])
        self.offset = end
        return records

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

    def _recv_now(self) -> int:
        """One read into `chunk` without waiting: how many bytes came (0: none were there)."""
        try:
            size = self.sock.recv_into(self.chunk)
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise can.CanOperationError(f"embedded bus: {exc.strerror or exc}") from None
        if not size:
            raise can.CanOperationError("embedded bus: the server closed the connection")
        return size

    def _keep(self, size: int) -> None:
        """Append the first `size` bytes of `chunk` to what is held back."""
        if self.offset:
            del self.buffer[:self.offset]
            self.offset = 0
        self.buffer += self.chunk[:size]

    def _fill(self, timeout: float | None) -> int:
        """Read what the socket has (waiting up to `timeout`): how many bytes came (0: nothing)."""
        while True:
            size = self._recv_now()
            if size:
                self._keep(size)
                return size
            if timeout == 0.0:
                return 0
            readable, _, _ = select.select([self.sock], [], [], timeout)
            if not readable:
                return 0
            timeout = 0.0

    def _read_all_now(self) -> None:
        """Read everything the socket holds now, without waiting: a read shorter than asked for
        found it empty (a TCP read returns all that is queued up to the size asked), which spares
        the read that would only raise EAGAIN."""
        while self._fill(0.0) == READ_CHUNK:
            pass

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
        return message_of(stamp, frame_id, flags, data[:dlc]), True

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
    return record_of(msg, time.time())
