"""Traces: every frame on the bus, written with python-can's writers, read back with its readers.

`TraceWriter` writes the candump `-L` log format for `.log` (python-can picks ASC for `.asc`, BLF
for `.blf`, ...). A candump line is formatted here, exactly as python-can's `CanutilsLogWriter`
formats it (`tests/test_trace_tools.py` compares them byte for byte), from a frame's fields: the
plant writes about 1,500 frames a second at 1x and 4,500 at 3x, and a `can.Message` of each
received frame plus the writer's general path was a fifth of the plant's Python time. It flushes at least every `flush_every_s` of wall time and on `close()`, so a
run stopped by Ctrl-C or SIGTERM leaves a complete file, and one killed outright leaves at most
the last fraction of a second unwritten, never a corrupt complete line.

An `.mf4` trace (`isg_hil.bus.mf4`) is written as a candump log beside it (`NAME.mf4.part.log`)
while the run lasts and converted at `close()`: an MDF4 file is only valid once it is closed, so
a killed run leaves the part log, complete up to its last flush, which `isg-hil trace convert`
turns into the `.mf4`.
"""

from __future__ import annotations

import io
import struct
import time
from collections import defaultdict
from pathlib import Path

import can
import numpy as np
from can.io.canutils import CAN_ERR_BUSERROR, CAN_ERR_FLAG

from isg_hil.bus.codec import BusContract
from isg_hil.bus.mf4 import is_mf4
from isg_hil.bus.wire import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE, flags_of, message_of
from isg_hil.errors import UserError

ERROR_FRAME_ID = f"{CAN_ERR_FLAG | CAN_ERR_BUSERROR:08X}"      # what candump logs as an error frame's ID


class TraceError(ValueError, UserError):
    """A trace that cannot be written or read (one-line message)."""


def mf4_support():
    """`isg_hil.bus.mf4`, or a one-line TraceError that names the extra it needs."""
    from isg_hil.bus import mf4

    try:
        mf4.require()
    except mf4.Mf4Unavailable as exc:
        raise TraceError(str(exc)) from None
    return mf4


class TraceWriter:
    def __init__(self, path: Path, channel: str = "can0", flush_every_s: float = 0.1):
        self.path = Path(path)
        self.part = None                    # the candump log an .mf4 trace is recorded in first
        if is_mf4(self.path):
            mf4_support()
            self.part = self.path.with_name(self.path.name + ".part.log")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.part is not None:
                self.writer = can.CanutilsLogWriter(self.part, channel=channel)
            elif self.path.suffix == ".log":
                self.writer = can.CanutilsLogWriter(self.path, channel=channel)
            else:
                self.writer = can.Logger(self.path)
        except (OSError, ValueError) as exc:
            raise TraceError(f"cannot write trace {self.path}: {getattr(exc, 'strerror', None) or exc}") from None
        self.flush_every = flush_every_s
        self.next_flush = time.monotonic() + flush_every_s
        self.frames = 0
        self.closed = False
        self.candump = isinstance(self.writer, can.CanutilsLogWriter)
        name = self.writer.channel if self.candump else ""
        self.channel = f"can{name}" if name.isdigit() else name     # as python-can names a numbered channel

    def write(self, msg: can.Message) -> None:
        if self.candump and msg.channel is None and not msg.is_fd and msg.timestamp is not None:
            self.write_frame(msg.timestamp, msg.arbitration_id, flags_of(msg), msg.data, msg.is_rx)
        else:
            self.writer.on_message_received(msg)
            self.frames += 1

    def write_frame(self, stamp: float, frame_id: int, flags: int, data: bytes, rx: bool = True) -> None:
        """One classic CAN frame (`bus.wire` flags) without a `can.Message`: in a candump log the line
        python-can's `CanutilsLogWriter` writes for it, in any other format its `can.Message`."""
        if not self.candump:
            self.write(message_of(stamp, frame_id, flags, data, rx))
            return
        writer = self.writer
        if writer.last_timestamp is None:        # python-can clamps every stamp to the first frame's
            writer.last_timestamp = stamp or 0.0
        if stamp < writer.last_timestamp:
            stamp = writer.last_timestamp
        if flags & FLAG_ERROR:
            ident, eol = ERROR_FRAME_ID, "\n"
        else:
            ident, eol = f"{frame_id:08X}" if flags & FLAG_EXTENDED else f"{frame_id:03X}", " R\n" if rx else " T\n"
        body = "R" if flags & FLAG_REMOTE else data.hex().upper()
        writer.file.write(f"({stamp:f}) {self.channel} {ident}#{body}{eol}")
        self.frames += 1

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now >= self.next_flush:
            self.next_flush = now + self.flush_every
            file = getattr(self.writer, "file", None)
            if file is not None and not file.closed:
                file.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.writer.stop()
        if self.part is not None and self.part.exists():
            mf4_support().write_trace(list(read_trace(self.part)), self.path)
            self.part.unlink()


def read_trace(path: Path, warn=None):
    """Iterate the frames of a trace in any format python-can reads (by extension).

    A candump log whose last line was cut short (its writer was killed) yields every complete
    line and reports the cut through `warn(text)`; a line that is not a candump line is a
    `TraceError` naming its line number.
    """
    path = Path(path)
    if not path.is_file():
        raise TraceError(f"{path}: no such trace file")
    if path.suffix == ".log":
        yield from _read_candump(path, warn)
        return
    if is_mf4(path):
        mf4_support()
    try:
        reader = can.LogReader(path)
    except (ValueError, struct.error, EOFError, OSError) as exc:     # e.g. a BLF file with a bad header
        raise TraceError(f"{path}: not a readable {path.suffix} trace: {exc}") from None
    try:
        yield from reader
    except (ValueError, IndexError, KeyError, struct.error, EOFError) as exc:
        raise TraceError(f"{path}: corrupt trace: {exc}") from None
    finally:
        reader.stop()


def _read_candump(path: Path, warn):
    try:
        text = path.read_text(encoding="ascii")
    except UnicodeDecodeError as exc:
        raise TraceError(f"{path}: not a candump log (byte {exc.start} is not ASCII)") from None
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        if warn is not None:
            warn(f"{path}: the last line ({len(lines)}) is cut short (was the writer killed?); it is ignored")
        lines.pop()
    numbered = [(i + 1, line) for i, line in enumerate(lines) if line.strip()]
    reader = can.CanutilsLogReader(io.StringIO("".join(line for _, line in numbered)))
    count = 0
    try:
        for msg in reader:
            count += 1
            yield msg
    except (ValueError, IndexError, KeyError) as exc:
        number, line = numbered[min(count, len(numbered) - 1)]
        raise TraceError(f"{path}: line {number} is not a candump -L line ({exc}): {line.strip()[:60]!r}") from None


def decode_frames(path: Path, contract: BusContract, warn=None):
    """(timestamp, message name, decoded signals) per frame; unknown IDs give name None; the frames
    of the diagnostic messages their ISO-TP frame type and, reassembled, their UDS service."""
    from isg_hil.bus.uds_frames import UdsReassembler

    uds = UdsReassembler(contract.diagnostics) if contract.diagnostics is not None else None
    for msg in read_trace(path, warn):
        codec = contract.by_id.get(msg.arbitration_id)
        if codec is None and uds is not None and uds.handles(msg.arbitration_id) and not msg.is_extended_id:
            yield msg.timestamp, contract.diagnostic_names[msg.arbitration_id], uds.feed(msg.arbitration_id, bytes(msg.data))
            continue
        if codec is None:
            yield msg.timestamp, None, {"id": f"0x{msg.arbitration_id:03X}", "data": msg.data.hex()}
            continue
        try:
            yield msg.timestamp, codec.name, codec.message.decode(bytes(msg.data), decode_choices=True)
        except Exception as exc:  # cantools raises DecodeError or struct errors for a short frame
            yield msg.timestamp, codec.name, {"error": f"undecodable ({len(msg.data)} bytes): {exc}"}


def trace_stats(path: Path, contract: BusContract, warn=None) -> dict:
    """Per message: frame count, median and p99 period (s), the DBC cycle time, CRC errors."""
    stamps: dict[str, list[float]] = defaultdict(list)
    crc_errors: dict[str, int] = defaultdict(int)
    for msg in read_trace(path, warn):
        codec = contract.by_id.get(msg.arbitration_id)
        name = codec.name if codec else f"0x{msg.arbitration_id:03X}"
        stamps[name].append(msg.timestamp)
        if codec is not None and not codec.crc_ok(bytes(msg.data)):
            crc_errors[name] += 1
    out = {}
    for name, ts in stamps.items():
        periods = np.diff(np.sort(np.array(ts)))
        codec = contract.by_name.get(name)
        out[name] = {
            "frames": len(ts),
            "period_s_median": float(np.median(periods)) if periods.size else None,
            "period_s_p99": float(np.percentile(periods, 99)) if periods.size else None,
            "cycle_time_s": codec.cycle_s if codec else None,
            "crc_errors": crc_errors[name],
        }
    return out


TRACE_FORMATS = (".log", ".asc", ".blf", ".csv", ".trc", ".mf4")


def convert_trace(source: Path, target: Path, warn=None) -> int:
    """Copy every frame of `source` into `target`, the formats chosen by the file extensions
    (python-can's readers and writers); returns the number of frames."""
    source, target = Path(source), Path(target)
    if target.suffix.lower() not in TRACE_FORMATS:
        raise TraceError(f"{target}: unknown trace format '{target.suffix}' (known: {', '.join(TRACE_FORMATS)})")
    if target.resolve() == source.resolve():
        raise TraceError(f"{target}: the output would overwrite the input")
    frames = list(read_trace(source, warn))          # read all first: a corrupt input writes nothing
    if is_mf4(target):
        return mf4_support().write_trace(frames, target)     # in one piece (python-can's MF4Writer: frame by frame)
    integer_channels = target.suffix.lower() in (".asc", ".blf")
    writer = TraceWriter(target, flush_every_s=1.0)
    try:
        for msg in frames:
            if integer_channels and not isinstance(msg.channel, int):
                msg.channel = None                   # ASC/BLF number their channels; "can0" -> the default 1
            elif not integer_channels and isinstance(msg.channel, int):
                msg.channel = f"can{msg.channel - 1}"   # ASC/BLF count channels from 1, SocketCAN from can0
            writer.write(msg)
    finally:
        writer.close()
    return len(frames)


def decode_to_csv(path: Path, contract: BusContract, out: Path, warn=None) -> int:
    """Write the decoded signals in long form: time_s, message, signal, value (one row per signal)."""
    import csv

    rows = 0
    with Path(out).open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time_s", "message", "signal", "value"])
        for t, name, signals in decode_frames(path, contract, warn):
            for signal, value in signals.items():
                writer.writerow([f"{t:.6f}", name or "unknown", signal, value])
                rows += 1
    return rows
