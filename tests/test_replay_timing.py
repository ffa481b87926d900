"""`isg-hil replay` knows whether it kept the trace's timing: late sends make differences inconclusive."""

import dataclasses
import time

import can

from isg_hil.bus.codec import BusContract
from isg_hil.bus.compare import SignalDiff, compare
from isg_hil.shell.common import StopFlag
from isg_hil.shell.replay import LATE_SHADOW_S, Replayed, judge, late_limit_s, replay


class SlowOnce(can.BusABC):
    """A bus whose send of one frame (the `slow_at`-th) takes `stall_s`; it receives nothing."""

    def __init__(self, slow_at: int, stall_s: float):
        self.sent, self.slow_at, self.stall_s = [], slow_at, stall_s
        super().__init__(channel="slow")

    def _recv_internal(self, timeout):
        return None, False

    def send(self, msg, timeout=None):
        self.sent.append(msg.arbitration_id)
        if len(self.sent) == self.slow_at:
            time.sleep(self.stall_s)


def frames(n, period_s):
    return [(i * period_s, 0x0C0, bytes(8)) for i in range(n)]


def test_the_late_limit_is_half_the_shortest_status_cycle_in_wall_time():
    shortest = min(c.cycle_s for c in BusContract().status)
    assert late_limit_s(BusContract(), 1.0) == 0.5 * shortest
    assert late_limit_s(BusContract(), 4.0) == 0.5 * shortest / 4.0


def test_a_send_held_up_is_noted_with_its_trace_time_and_lateness():
    bus = SlowOnce(slow_at=5, stall_s=0.05)
    try:
        done = replay(bus, frames(20, 0.002), StopFlag(), late_s=0.005)
    finally:
        bus.shutdown()
    assert len(bus.sent) == 20
    assert done.late and done.late[0][0] == 5 * 0.002            # the frame after the held-up send
    assert all(late > 0.005 for _, late in done.late) and max(late for _, late in done.late) >= 0.04
    assert "status frames left more than 5.0 ms late" in done.fell_behind()


def diff(mismatched):
    return SignalDiff("HCU_McuCommand", "IsgTorqueRequest", 1000, mismatched, 9.0, 0.5, 1.0 if mismatched else None)


def test_a_replay_that_kept_time_judges_every_frame():
    kept = Replayed([], 0.005)
    assert kept.fell_behind() is None
    asked = []
    compare_with = lambda excluded: asked.append(excluded) or [diff(3)]
    shown, code, note = judge(compare_with, kept, 3.0, 0.015)
    assert (code, note, asked) == (1, None, [()]) and shown[0].mismatched == 3


def test_differences_only_after_late_frames_are_inconclusive_and_elsewhere_a_failure():
    behind = Replayed([], 0.005, late=[(12.5, 0.04)])
    assert behind.shadows(3.0, 0.015) == [(37.5 - 0.015, (12.5 + 0.04) * 3.0 + LATE_SHADOW_S)]
    only_in_shadow = lambda excluded: [diff(0 if excluded else 4)]
    shown, code, note = judge(only_in_shadow, behind, 3.0, 0.015)
    assert code == 3 and note.startswith("inconclusive: the replay fell behind") and "t = 12.50 s" in note
    assert shown[0].mismatched == 4                       # what differed is shown, not hidden
    everywhere = lambda excluded: [diff(2 if excluded else 6)]
    shown, code, note = judge(everywhere, behind, 3.0, 0.015)
    assert code == 1 and "fails all the same" in note and shown[0].mismatched == 2
    shown, code, note = judge(lambda excluded: [diff(0)], behind, 3.0, 0.015)
    assert code == 0 and "every signal matched" in note


def test_compare_leaves_out_recorded_frames_inside_the_windows():
    contract = BusContract()
    codec = contract.commands[0]
    cmd = contract.command_defaults()
    frames = [(i * codec.cycle_s, codec.frame_id, codec.encode(cmd, i)) for i in range(100)]
    other = dataclasses.replace(cmd, **{codec.bindings[0].field: codec.bindings[0].maximum * codec.bindings[0].to_si})
    changed = [(t, i, codec.encode(other, n) if 0.3 <= t <= 0.5 else p) for n, (t, i, p) in enumerate(frames)]
    args = (contract, frames, changed, 1.0, 0.0, 1.5, {})
    judged = {d.signal: d for d in compare(*args, messages=[codec])}[codec.bindings[0].signal]
    assert judged.mismatched > 0
    left = {d.signal: d for d in compare(*args, messages=[codec], excluded=[(0.25, 0.4), (0.35, 0.55)])}
    assert left[codec.bindings[0].signal].mismatched == 0
    assert left[codec.bindings[0].signal].compared < judged.compared
