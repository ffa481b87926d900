"""Open-loop regression of an HCU: replay a trace's plant-side frames, compare its commands.

`isg-hil replay TRACE` sends every status frame of a recorded trace (payloads unchanged, counters
and CRCs included) at its recorded (wall-clock) time to an HCU on the bus (ours, or `--hcu-cmd`),
which runs at the time scale the trace was recorded at; it records the command frames the HCU sends
back and compares them with the recorded ones, signal by signal, in simulated time. A recorded
command value matches when a replayed frame of the same message within `slack` cycles of its time
carries the same value within the signal's tolerance (default: exact for integer signals such as
modes and gears, two steps of the DBC resolution for physical ones), since the HCU's cycle is not
phase-locked to the replay.
"""

from __future__ import annotations

import time
from bisect import bisect_left, bisect_right
from collections import defaultdict
from dataclasses import dataclass

import can

from isg_hil.bus.codec import BusContract
from isg_hil.bus.trace import TraceError, read_trace
from isg_hil.shell.common import BenchError, StopFlag


@dataclass
class SignalDiff:
    message: str
    signal: str
    compared: int
    mismatched: int
    worst: float               # the largest deviation of the best match, DBC units
    tolerance: float
    first_mismatch_s: float | None
    allowed_share: float = 0.0     # the share of mismatched frames still accepted

    @property
    def ok(self) -> bool:
        return self.mismatched <= self.allowed_share * self.compared


def load_frames(path, contract: BusContract, warn=None):
    """(status frames, command frames) of a trace as (t from the first frame, id, payload)."""
    status, commands = [], []
    command_ids = {c.frame_id for c in contract.commands}
    status_ids = {c.frame_id for c in contract.status}
    t0 = None
    for msg in read_trace(path, warn):
        t0 = msg.timestamp if t0 is None else t0
        row = (msg.timestamp - t0, msg.arbitration_id, bytes(msg.data))
        if msg.arbitration_id in status_ids:
            status.append(row)
        elif msg.arbitration_id in command_ids:
            commands.append(row)
    if not status:
        raise TraceError(f"{path}: no plant-side status frames of {contract.path} in it")
    if not commands:
        raise TraceError(f"{path}: no HCU command frames of {contract.path} in it: nothing to compare with")
    status.sort(key=lambda r: r[0])
    return status, commands


def from_hcu_start(status, commands, lead_s: float):
    """Drop the status frames sent before the recorded HCU joined (less `lead_s`, the time it
    needs to hear every status message once), so the replayed HCU starts at the same point of the
    cycle as the recorded one did: its timers (IdleStop's minimum run time) count from its start."""
    start = max(0.0, min(t for t, _, _ in commands) - lead_s)
    shift = lambda rows: [(t - start, i, d) for t, i, d in rows if t >= start]
    return shift(status), shift(commands)


def replay(bus: can.BusABC, status_frames, stop: StopFlag, watch=lambda: None):
    """Send the status frames at their recorded wall times; return the frames received meanwhile
    as (wall seconds from the first frame, id, payload)."""
    received = []
    start = time.monotonic() + 0.2
    for t, frame_id, payload in status_frames:
        due = start + t
        while True:
            msg = bus.recv(0.0)
            if msg is not None:
                received.append((time.monotonic() - start, msg.arbitration_id, bytes(msg.data)))
                continue
            left = due - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(left, 0.0005))
        if stop:
            break
        bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
        reason = watch()
        if reason:
            raise BenchError(reason)
    return received


def default_tolerance(signal) -> float:
    integer = signal.conversion.scale == 1 and signal.conversion.offset == 0 and not signal.is_float
    return 0.0 if integer else 2.0 * signal.conversion.scale


def compare(contract: BusContract, recorded, replayed, time_scale: float, skip_s: float, slack_cycles: float,
            tolerances: dict[str, float], allowed_share: float = 0.0) -> list[SignalDiff]:
    """Compare the command frames (times in wall seconds; compared in simulated seconds)."""
    decoded = {"recorded": defaultdict(list), "replayed": defaultdict(list)}
    for kind, frames in (("recorded", recorded), ("replayed", replayed)):
        for wall, frame_id, payload in frames:
            t = wall * time_scale
            codec = contract.by_id.get(frame_id)
            if codec is None or codec.sender != "HCU" or not codec.crc_ok(payload):
                continue
            decoded[kind][codec.name].append((t, codec.message.decode(payload, decode_choices=False)))
    out = []
    for codec in contract.commands:
        rec = decoded["recorded"][codec.name]
        rep = decoded["replayed"][codec.name]
        rep_t = [t for t, _ in rep]
        slack = slack_cycles * codec.cycle_s
        for b in codec.bindings:
            signal = codec.message.get_signal_by_name(b.signal)
            tol = tolerances.get(b.signal, default_tolerance(signal))
            compared = mismatched = 0
            worst, first = 0.0, None
            for t, values in rec:
                if t < skip_s:
                    continue
                lo, hi = bisect_left(rep_t, t - slack), bisect_right(rep_t, t + slack)
                if lo == hi:
                    continue            # the HCU sent nothing near this time (its start, the end)
                compared += 1
                best = min(abs(rep[i][1][b.signal] - values[b.signal]) for i in range(lo, hi))
                if best > tol:
                    mismatched += 1
                    first = t if first is None else first
                worst = max(worst, best)
            out.append(SignalDiff(codec.name, b.signal, compared, mismatched, worst, tol, first, allowed_share))
    return out
