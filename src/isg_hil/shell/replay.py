"""Open-loop regression of an HCU: replay a trace's plant-side frames, compare its commands.

`isg-hil replay TRACE` sends every status frame of a recorded trace (payloads unchanged, counters
and CRCs included) at its recorded (wall-clock) time to an HCU on the bus (ours, or `--hcu-cmd`),
which runs at the time scale the trace was recorded at; it records the command frames the HCU sends
back and compares them with the recorded ones, signal by signal, in simulated time. A recorded
command value matches when a replayed frame of the same message within `slack` cycles of its time
carries the same value within the signal's tolerance (default: exact for integer signals such as
modes and gears, two steps of the DBC resolution for physical ones), since the HCU's cycle is not
phase-locked to the replay (`isg_hil.bus.compare`).

The replay notes every status frame that left later than half the shortest status cycle (simulated
time) after its recorded time: the host did not keep the trace's timing there, and the HCU may
have read that frame a cycle late. The HCU is then judged on the command frames outside a
`LATE_SHADOW_S` window after each late frame; differences only inside those windows are
inconclusive, not a failure of the HCU (`isg-hil replay` exits 3 and says where it fell behind).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import can

from isg_hil.bus.codec import BusContract
from isg_hil.bus.compare import SignalDiff, compare  # noqa: F401  (the comparison replay reports)
from isg_hil.bus.trace import TraceError, read_trace
from isg_hil.realtime.loop import SystemTimebase, sched_fifo_in_effect, try_realtime_priority
from isg_hil.shell.common import ShellError, StopFlag, drain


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


LATE_SHADOW_S = 1.0     # simulated seconds after a late frame in which the HCU's commands may still show it


@dataclass
class Replayed:
    """What a replay received, and how well it kept the trace's timing."""

    frames: list                                  # (wall s from the first frame, id, payload) received
    late_limit_s: float                           # a send later than this (wall s) counts as late
    late: list = field(default_factory=list)      # (trace t s, wall s late) of each late send

    def fell_behind(self) -> str | None:
        """One line on where the replay did not keep time, or None."""
        if not self.late:
            return None
        t, late = max(self.late, key=lambda x: x[1])
        return (f"{len(self.late)} status frames left more than {self.late_limit_s * 1e3:.1f} ms late "
                f"(worst {late * 1e3:.1f} ms, at t = {t:.2f} s of the trace)")

    def shadows(self, time_scale: float, slack_s: float) -> list[tuple[float, float]]:
        """The windows of simulated time in which a late frame may have changed the HCU's commands:
        from `slack_s` before it was due to `LATE_SHADOW_S` after it left."""
        return [(t * time_scale - slack_s, (t + late) * time_scale + LATE_SHADOW_S) for t, late in self.late]


def judge(compare_with, replayed: Replayed, time_scale: float, slack_s: float):
    """(signal diffs to show, exit code, note): every command frame compared when the replay kept
    time; else the frames outside the late frames' shadows judge the HCU (1 where they differ),
    and differences only inside them are inconclusive (3). `compare_with(excluded)` compares."""
    full = compare_with(())
    behind = replayed.fell_behind()
    if behind is None:
        return full, (1 if any(not d.ok for d in full) else 0), None
    outside = compare_with(replayed.shadows(time_scale, slack_s))
    if any(not d.ok for d in outside):
        return outside, 1, (f"the replay fell behind the trace ({behind}); the signals differ outside "
                            f"{LATE_SHADOW_S:g} s after each late frame too, so the HCU fails all the same")
    if any(not d.ok for d in full):
        return full, 3, (f"inconclusive: the replay fell behind the trace: {behind}; the signals differ only "
                         f"within {LATE_SHADOW_S:g} s after a late frame, which the HCU may have read a cycle "
                         "late: not judged (run it again on a quieter machine)")
    return full, 0, f"the replay fell behind the trace ({behind}); every signal matched all the same"


def late_limit_s(contract: BusContract, time_scale: float) -> float:
    """Half the shortest status cycle, in wall seconds at `time_scale`."""
    return 0.5 * min(c.cycle_s for c in contract.status) / time_scale


def replay(bus: can.BusABC, status_frames, stop: StopFlag, watch=lambda: None, late_s: float = float("inf")) -> Replayed:
    """Send the status frames at their recorded wall times; return the frames received meanwhile
    and the sends later than `late_s`. The sender runs in the plant's class while it replays
    (SCHED_FIFO where permitted, as the plant process that recorded the frames): as a normal task
    on a loaded machine it sent frames late and the HCU's answers drifted from the recorded ones."""
    realtime = sched_fifo_in_effect(try_realtime_priority())
    try:
        return _send_and_receive(bus, status_frames, stop, watch, Replayed([], late_s))
    finally:
        if realtime:                     # the comparison after it is no real-time work
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


POLL_S = 0.0005          # between reads of a bus without a socket to wait on (socketcand's client)


def _send_and_receive(bus: can.BusABC, status_frames, stop: StopFlag, watch, out: Replayed) -> Replayed:
    tb, received = SystemTimebase(bus), out.frames       # waits in select on the bus's socket where it has one
    start = tb.perf() + 0.2
    for t, frame_id, payload in status_frames:
        due = start + t
        while True:
            now = tb.perf()
            received.extend((now - start, frame_id_, data) for _, frame_id_, _, data in drain(bus))
            if tb.perf() >= due:
                break
            tb.wait(due if tb.wakes_for_frames else min(due, tb.perf() + POLL_S))
        if stop:
            break
        late = tb.perf() - due
        bus.send(can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False))
        if late > out.late_limit_s:
            out.late.append((t, late))
        reason = watch()
        if reason:
            raise ShellError(reason)
    return out
