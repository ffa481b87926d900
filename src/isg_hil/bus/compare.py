"""Compare two sets of frames signal by signal, with tolerances and time slack.

Used by `isg-hil replay` (recorded against replayed HCU commands) and `isg-hil trace diff` (two
traces). A frame's value in the first set matches when a frame of the same message in the second
set, within `slack` cycles of that message around the same time, carries the same value within the
signal's tolerance (default: exact for integer signals such as modes and gears, two steps of the
DBC resolution for physical ones): two runs' cycles are never phase-locked.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections import defaultdict
from dataclasses import dataclass

from isg_hil.bus.codec import BusContract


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


def default_tolerance(signal) -> float:
    integer = signal.conversion.scale == 1 and signal.conversion.offset == 0 and not signal.is_float
    return 0.0 if integer else 2.0 * signal.conversion.scale


def merged(windows) -> list[tuple[float, float]]:
    """Overlapping (from, to) windows joined, in order."""
    out: list[list[float]] = []
    for lo, hi in sorted(windows):
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(lo, hi) for lo, hi in out]


def compare(contract: BusContract, recorded, replayed, time_scale: float, skip_s: float, slack_cycles: float,
            tolerances: dict[str, float], allowed_share: float = 0.0, messages=None,
            excluded=()) -> list[SignalDiff]:
    """Compare two sets of frames (t wall seconds, id, payload) of the `messages` (default: the
    HCU's commands) signal by signal, in simulated time (wall × time_scale); recorded frames
    inside one of the `excluded` (from, to) windows of simulated time are not compared."""
    windows = merged(excluded)
    starts = [lo for lo, _ in windows]

    def left_out(t: float) -> bool:
        i = bisect_right(starts, t) - 1
        return i >= 0 and t <= windows[i][1]

    codecs = contract.commands if messages is None else messages
    names = {c.name for c in codecs}
    decoded = {"recorded": defaultdict(list), "replayed": defaultdict(list)}
    for kind, frames in (("recorded", recorded), ("replayed", replayed)):
        for wall, frame_id, payload in frames:
            t = wall * time_scale
            codec = contract.by_id.get(frame_id)
            if codec is None or codec.name not in names or not codec.crc_ok(payload):
                continue
            decoded[kind][codec.name].append((t, codec.message.decode(payload, decode_choices=False)))
    out = []
    for codec in codecs:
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
                if t < skip_s or (windows and left_out(t)):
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
