"""The socketcand protocol's raw mode, spoken by the embedded bus relay to clients without isg-hil.

socketcand (linux-can/socketcand) serves a CAN bus over TCP in ASCII; python-can ships a client
(`interface="socketcand"`), and so do other CAN tools and many firmware test rigs. The relay
speaks the server side of its raw mode, so an HCU that has only python-can (or a C program with
a TCP socket) joins the embedded bus. One session per TCP client, no sockets here:

    server  < hi >                          on connect
    client  < open vcan0 >                  server  < ok >   (another bus: < error could not open bus >, closed)
    client  < rawmode >                     server  < ok >, then every bus frame as
    server  < frame 123 1718000000.123456 0102030405060708 >
    client  < send 123 8 1 2 3 4 5 6 7 8 >  a frame on the bus (ID of 8 hex digits: extended)
    client  < echo >                        server  < echo >
    client  < bcmmode >                     server  < ok >, frames stop

As socketcand does, a malformed `< send >` is dropped without a reply (counted here) and any
other command is answered `< error unknown command >`. The broadcast manager's commands (`add`,
`update`, `delete`, `subscribe`, `filter`) are not served: raw mode is what CAN clients use.
Remote and error frames are not passed to socketcand clients (its raw mode has no syntax for
remote frames); classic CAN only, as on the rest of the embedded bus.
"""

from __future__ import annotations

import time

from isg_hil.bus.wire import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, RECORD

HELLO = b"< hi >"
OK = b"< ok >"
UNKNOWN = b"< error unknown command >"
NO_SUCH_BUS = b"< error could not open bus >"
MAX_COMMAND = 256                          # a command longer than this without its '>' is garbage
DEFAULT_BUS_NAME = "vcan0"                 # so an HCU configured for SocketCAN keeps its channel name

NEW, BCM, RAW, CLOSED = "new", "bcm", "raw", "closed"


def frame_text(record_block: bytes) -> bytes:
    """`< frame ... >` for every data frame among the relay records of `record_block`."""
    out = []
    for stamp, frame_id, flags, dlc, data in RECORD.iter_unpack(record_block):
        if flags & (FLAG_REMOTE | FLAG_ERROR):
            continue
        ident = f"{frame_id:08X}" if flags & FLAG_EXTENDED else f"{frame_id:03X}"
        out.append(f"< frame {ident} {stamp:.6f} {data[:dlc].hex().upper()} >")
    return "".join(out).encode("ascii")


def parse_send(text: str) -> bytes | None:
    """The relay record for `< send ID DLC B0 .. >` (its body), or None if it is malformed."""
    parts = text.split()
    if len(parts) < 2:
        return None
    ident, dlc_text, data_text = parts[0], parts[1], parts[2:]
    try:
        frame_id, dlc = int(ident, 16), int(dlc_text, 16)
        data = bytes(int(b, 16) for b in data_text)
    except ValueError:
        return None
    extended = len(ident) == 8
    if dlc > 8 or len(data) != dlc or frame_id > (0x1FFFFFFF if extended else 0x7FF):
        return None
    return RECORD.pack(time.time(), frame_id, FLAG_EXTENDED if extended else 0, dlc, data.ljust(8, b"\0"))


class Session:
    """One socketcand client's state: feed it what the client sent, get back the replies to it
    and the frames it put on the bus (as relay records)."""

    def __init__(self, bus_name: str = DEFAULT_BUS_NAME):
        self.bus_name = bus_name
        self.state = NEW
        self.buffer = b""
        self.malformed = 0
        self.raw_since: float | None = None    # monotonic time of the `< ok >` to `< rawmode >`

    @property
    def receives_frames(self) -> bool:
        return self.state == RAW

    def feed(self, data: bytes) -> tuple[bytes, bytes]:
        """(replies to the client, records for the bus) for the bytes the client sent."""
        self.buffer += data
        replies, records = [], []
        while self.state != CLOSED:
            start = self.buffer.find(b"<")
            if start < 0:
                self.buffer = b""
                break
            end = self.buffer.find(b">", start)
            if end < 0:
                self.buffer = self.buffer[start:]
                if len(self.buffer) > MAX_COMMAND:
                    self.buffer = b""
                break
            command = self.buffer[start + 1:end].decode("ascii", "replace").strip()
            self.buffer = self.buffer[end + 1:]
            reply, record = self._command(command)
            if reply:
                replies.append(reply)
            if record:
                records.append(record)
        return b"".join(replies), b"".join(records)

    def _command(self, command: str) -> tuple[bytes | None, bytes | None]:
        verb, _, rest = command.partition(" ")
        if verb == "echo":
            return b"< echo >", None
        if self.state == NEW:
            if verb == "open":
                if rest.strip() != self.bus_name:
                    self.state = CLOSED
                    return NO_SUCH_BUS, None
                self.state = BCM
                return OK, None
            return UNKNOWN, None
        if verb == "send":
            record = parse_send(rest)
            if record is None:
                self.malformed += 1
            return None, record
        if verb == "rawmode" and self.state == BCM:
            self.state, self.raw_since = RAW, time.monotonic()
            return OK, None
        if verb == "bcmmode" and self.state == RAW:
            self.state, self.raw_since = BCM, None
            return OK, None
        return UNKNOWN, None
