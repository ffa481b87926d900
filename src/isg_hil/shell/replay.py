"""Open-loop regression of an HCU: replay a trace's plant-side frames, compare its commands.

`isg-hil replay TRACE` sends every status frame of a recorded trace (payloads unchanged, counters
and CRCs included) at its recorded (wall-clock) time to an HCU on the bus (ours, or `--hcu-cmd`),
which runs at the time scale the trace was recorded at; it records the command frames the HCU sends
back and compares them with the recorded ones, signal by signal, in simulated time. A recorded
command value matches when a replayed frame of the same message within `slack` cycles of its time
carries the same value within the signal's tolerance (default: exact for integer signals such as
modes and gears, two steps of the DBC resolution for physical ones), since the HCU's cycle is not
phase-locked to the replay (`isg_hil.bus.compare`).
"""

from __future__ import annotations

import os
import time

import can

from isg_hil.bus.codec import BusContract
from isg_hil.bus.compare import SignalDiff, compare  # noqa: F401  (the comparison replay reports)
from isg_hil.bus.trace import TraceError, read_trace
from isg_hil.realtime.loop import sched_fifo_in_effect, try_realtime_priority
from isg_hil.shell.common import ShellError, StopFlag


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


def frames_of(path, contract: BusContract, warn=None):
    """Every DBC frame of a trace as (t from its first frame, id, payload)."""
    frames, t0 = [], None
    for msg in read_trace(path, warn):
        t0 = msg.timestamp if t0 is None else t0
        if msg.arbitration_id in contract.by_id:
            frames.append((msg.timestamp - t0, msg.arbitration_id, bytes(msg.data)))
    if not frames:
        raise TraceError(f"{path}: no frame of {contract.path} in it")
    return frames


def from_hcu_start(status, commands, lead_s: float):
    """Drop the status frames sent before the recorded HCU joined (less `lead_s`, the time it
    needs to hear every status message once), so the replayed HCU starts at the same point of the
    cycle as the recorded one did: its timers (IdleStop's minimum run time) count from its start."""
    start = max(0.0, min(t for t, _, _ in commands) - lead_s)
    shift = lambda rows: [(t - start, i, d) for t, i, d in rows if t >= start]
    return shift(status), shift(commands)


def replay(bus: can.BusABC, status_frames, stop: StopFlag, watch=lambda: None):
    """Send the status frames at their recorded wall times; return the frames received meanwhile
    as (wall seconds from the first frame, id, payload). The sender runs in the plant's class while
    it replays (SCHED_FIFO where permitted, as the plant process that recorded the frames): as a
    normal task on a loaded machine it sent frames late and the HCU's answers drifted from the
    recorded ones."""
    realtime = sched_fifo_in_effect(try_realtime_priority())
    try:
        return _send_and_receive(bus, status_frames, stop, watch)
    finally:
        if realtime:                     # the comparison after it is no real-time work
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _send_and_receive(bus: can.BusABC, status_frames, stop: StopFlag, watch) -> list:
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
            raise ShellError(reason)
    return received
