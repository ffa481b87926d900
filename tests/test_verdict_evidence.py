"""A stall voids a failed verdict only if it began before the failure was on the bus.

The harness voids a failure when the bench overran, the relay or the HCU waited for a CPU, or the
host took a CPU; but a stall can only change what the bus carries after it began. A failure whose
evidence ends earlier (a launch that had not reached its speed by the time required, the first gap
as long as the receivers' timeout) stands. These tests drive the rule with fake runs, no bus.
"""

import time
from types import SimpleNamespace

import can
import numpy as np
import pytest

from isg_hil.bus.codec import BusContract
from isg_hil.testing.busview import BusView, PeriodCheck
from isg_hil.testing.checks import value_at
from isg_hil.testing.plugin import HCU_STARVED, LIMITS_KEY, BenchRun, _Evidence, _judged, _void

LIMITS = {"max_stall_hcu_cycles": 2.0, "max_hcu_wait_hcu_cycles": 2.0, "attempts": 3}
CONFIG = SimpleNamespace(stash={LIMITS_KEY: LIMITS})


class FakeRun(SimpleNamespace):
    """What `_void` reads of a `BenchRun`: episodes in simulated s, as [t_from, t_to, ms]."""

    def stop(self):
        return {"bus": {"bench_stalls": self.stalls}}

    def relay_waits(self, relay):
        return self.relay

    def machine_freezes(self, probes):
        return self.freezes

    def hcu_waits(self):
        return self.waits

    def bench_hurt(self, late_ms, gap_ms):
        return self.hurt


def harness(**episodes):
    run = FakeRun(scenario="launch_from_standstill", slow=None, **{
        "stalls": [], "relay": [], "freezes": [], "waits": [], "hurt": [[0.0, 100.0, 0.0]], **episodes})
    hil = SimpleNamespace(relay_watch=None, freezes=None, hcu_cycle_s=0.01)
    return SimpleNamespace(time_scale=1.0, hil=hil, runs=[run]), run


def test_a_host_freeze_after_the_failure_was_on_the_bus_does_not_void_it():
    bench, run = harness(freezes=[[17.55, 17.58, 22.1]])          # the CI run's freeze, limit 20 ms at 1x
    assert "the host took it" in _void(bench, CONFIG, None)        # all stalls: what a pass records
    assert _void(bench, CONFIG, {id(run): 10.5}) is None           # the launch failed by 10.5 s
    assert "by 22.1 ms at t = 17.55 s" in _void(bench, CONFIG, {id(run): 17.6})


def test_a_stall_just_after_the_evidence_still_voids_it_by_the_margin_of_a_late_frame():
    bench, run = harness(stalls=[[10.515, 10.6, 25.0]])
    assert _void(bench, CONFIG, {id(run): 10.5}) is not None       # within 2 HCU cycles of the evidence
    assert _void(bench, CONFIG, {id(run): 10.48}) is None


def test_the_starvation_that_made_the_first_gap_names_the_error_not_a_later_freeze():
    bench, run = harness(freezes=[[2.93, 2.96, 27.3]], waits=[[1.21, 1.28, 60.0]])
    assert "the bench overran" in _void(bench, CONFIG, None)
    assert _void(bench, CONFIG, {id(run): 1.24}).startswith(HCU_STARVED)


def test_stalls_below_the_limit_never_void():
    bench, run = harness(freezes=[[1.0, 1.01, 9.0]], waits=[[2.0, 2.01, 5.0]])
    assert _void(bench, CONFIG, None) is None


def test_a_host_freeze_counts_only_where_it_met_the_bench():
    freeze = [[5.0, 5.03, 30.0]]
    bench, run = harness(freezes=freeze, hurt=[])              # no late frame, no pause of the HCU's frames
    assert _void(bench, CONFIG, None) is None
    bench, run = harness(freezes=freeze, hurt=[[5.04, 5.06, 3.0]])     # frames late right after it
    assert "the host took it" in _void(bench, CONFIG, None)
    bench, run = harness(freezes=freeze, hurt=[[4.98, 5.01, 40.0]])    # the HCU's gap across it
    assert "the host took it" in _void(bench, CONFIG, None)
    bench, run = harness(freezes=freeze, hurt=[[6.0, 6.1, 40.0]])      # a gap a second later: not this freeze
    assert _void(bench, CONFIG, None) is None


def test_the_view_keeps_late_deliveries_and_the_hcu_s_gaps_without_reading_them_as_evidence():
    contract = BusContract()
    view = BusView(None, contract)
    view.t0_wall = time.time() - 10.0
    ems = contract.commands[0]
    t0 = view.t0_wall
    for k, t in enumerate([1.00, 1.01, 1.02, 1.06, 1.07]):        # a 40 ms gap after 1.02 s
        view.on_message_received(can.Message(timestamp=t0 + t, arbitration_id=ems.frame_id, data=bytes(ems.length)))
    assert view.command_gaps(30.0) == [[pytest.approx(1.02), pytest.approx(1.06), pytest.approx(40.0)]]
    view = BusView(None, contract)
    view.t0_wall = time.time() - 10.0
    for late_s in (0.0, 0.030, 0.021, 0.0):                        # the relay held two frames
        view.on_message_received(can.Message(timestamp=time.time() - late_s, arbitration_id=ems.frame_id,
                                             data=bytes(ems.length)))
    (held,) = view.deliveries_late_by(20.0)
    assert held[2] == pytest.approx(30.0, abs=5.0) and held[1] - held[0] == pytest.approx(0.030, abs=0.005)
    assert view.deliveries_late_by(40.0) == []
    assert view.read_until == -np.inf


def test_a_uds_test_s_evidence_reaches_to_the_end_of_the_tester_s_last_wait_for_an_answer():
    bench, run = harness(freezes=[[12.0, 12.03, 22.1]])
    run.evidence_until = lambda: 5.0                               # the view was read up to 5 s
    run.process = SimpleNamespace(sim_time=lambda wall: wall - 1000.0)
    tester = SimpleNamespace(answered_wall=1011.0)                 # the last answer at 11 s
    item = SimpleNamespace(config=CONFIG, fixturenames=["bench", "uds"], funcargs={"uds": tester},
                           user_properties=[], stash={})
    assert _judged(item, bench, failed=True) is None               # the freeze at 12 s came after what was seen
    assert ("bench_overrun_after_evidence", _void(bench, CONFIG, None)) in item.user_properties
    tester.answered_wall = 1013.0                                  # an answer after it: the freeze may have made it
    assert "the host took it" in _judged(item, bench, failed=True)
    assert _judged(item, bench, failed=False) is None              # a pass stands over it


def fake_bench_run(read_until: float) -> BenchRun:
    view = SimpleNamespace(read_until=read_until)
    view.read_to = lambda t_to=np.inf: setattr(view, "read_until", max(view.read_until, min(t_to, 30.0)))
    return BenchRun("launch_from_standstill", None, view, None, None)


def test_a_failed_expect_ends_the_evidence_at_its_instant_and_a_plain_assert_at_what_was_read():
    run = fake_bench_run(read_until=18.0)
    assert run.evidence_until() == 18.0
    run.expect(True, "holds", seen_by=2.0)
    assert run.evidence_until() == 18.0                            # an expectation that held narrows nothing
    with pytest.raises(AssertionError, match="REQ-FUN-1: too slow"):
        run.expect(False, "REQ-FUN-1: too slow", seen_by=10.5)
    assert run.evidence_until() == 10.5


def test_what_a_test_takes_from_the_summary_is_evidence_of_the_whole_scenario():
    run = fake_bench_run(read_until=3.0)
    summary = _Evidence({"engine_stalls": 0}, lambda: run.view.read_to(25.0))
    assert run.evidence_until() == 3.0
    assert summary["engine_stalls"] == 0
    assert run.evidence_until() == 25.0


def test_the_view_counts_each_query_up_to_its_window_end_and_never_past_now():
    view = BusView(None, BusContract())
    view.t0_wall = time.time() - 5.0                               # simulated now: 5 s into the run
    assert view.read_until == -np.inf
    view.table("HCU_EmsCommand", 0.0, 1e9)
    assert view.read_until == pytest.approx(5.0, abs=0.5)          # a window into the future is read up to now
    view.t0_wall = time.time() - 100.0
    view.series("VehicleSpeed", 6.0, 12.0)
    view.period("HCU_EmsCommand", 1.0, 2.0)
    assert view.read_until == 12.0
    value_at(view, "EngineSpeed", np.array([13.0, 14.5]))          # the value in force at each instant
    assert view.read_until == 14.5


def test_the_first_gap_is_on_the_bus_once_it_has_lasted_the_limit():
    p = PeriodCheck("HCU_EmsCommand", 10.0, 5, 10.0, 40.0, 40.0, np.array([0.0, 0.01, 0.02, 0.06, 0.07]))
    assert p.first_gap_seen(30.0) == pytest.approx(0.05)
    assert p.first_gap_seen(50.0) is None
