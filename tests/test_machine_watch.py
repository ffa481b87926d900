"""What the bench measures of the machine: run-queue waits, memory, scheduling classes, and the
safe-state events a run's stalls explain."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from isg_hil.realtime.memory import MemoryWatch
from isg_hil.realtime.schedclass import SchedulingClass, SchedulingClassError, parse_scheduling_class
from isg_hil.realtime.schedstat import RunQueueWatch, available
from isg_hil.shell.overruns import explain_safe_states
from isg_hil.testing.plugin import hcu_starved

needs_schedstat = pytest.mark.skipif(not available() or not hasattr(os, "sched_setaffinity"),
                                     reason="no /proc/PID/schedstat (Linux only)")


@needs_schedstat
def test_a_process_that_shares_its_cpu_waits_and_one_that_sleeps_does_not():
    busy = [subprocess.Popen([sys.executable, "-c", "import os\nos.sched_setaffinity(0, {0})\nwhile True: pass"])
            for _ in range(2)]
    sleeper = subprocess.Popen([sys.executable, "-c", "import time\ntime.sleep(30)"])
    try:
        time.sleep(0.3)                                   # both hogs pinned to CPU 0
        shared, alone = RunQueueWatch(busy[0].pid).start(), RunQueueWatch(sleeper.pid).start()
        time.sleep(1.5)
        shared.stop(), alone.stop()
    finally:
        for p in [*busy, sleeper]:
            p.kill()
            p.wait()
    waited = sum(ms for _, _, ms in shared.episodes)
    assert waited > 300, shared.episodes                   # half of 1.5 s, give or take the scheduler
    assert sum(ms for _, _, ms in alone.episodes) < 20, alone.episodes
    assert all(a <= b for a, b, _ in shared.episodes)


HOG = """import os, sys, time
os.sched_setaffinity(0, {0})
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
began = time.time()
while time.time() - began < 0.1:
    pass
print(began, flush=True)
"""


@needs_schedstat
@pytest.mark.skipif(os.cpu_count() < 2 or not __import__("isg_hil.realtime.freeze", fromlist=["permitted"]).permitted(),
                    reason="needs two CPUs and SCHED_FIFO")
def test_a_wait_is_dated_from_no_later_than_its_start_though_the_kernel_counts_it_at_its_end():
    """The kernel adds a run-queue wait to schedstat when the task gets its CPU back: a watch that
    dated the wait from its sample before that dated it from its end, and a failure that began with
    the wait then looked as if it came before it. A task waking every millisecond on CPU 0, a
    real-time hog spinning there 100 ms: the episode begins no later than the hog did."""
    waker = subprocess.Popen([sys.executable, "-c", "import os, time\nos.sched_setaffinity(0, {0})\n"
                                                    "while True: time.sleep(0.001)"])
    mine = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {1})                          # the watch thread: not on the hog's CPU
    try:
        time.sleep(0.3)
        watch = RunQueueWatch(waker.pid, min_wait_ms=5.0).start()
        time.sleep(0.2)
        hog = subprocess.run([sys.executable, "-c", HOG], capture_output=True, text=True, timeout=30, check=True)
        time.sleep(0.2)
        watch.stop()
    finally:
        os.sched_setaffinity(0, mine)
        waker.kill()
        waker.wait()
    began = float(hog.stdout.split()[0])
    long = [e for e in watch.episodes if e[2] >= 50.0]
    assert long, watch.episodes
    assert long[0][0] <= began + 0.002 and long[0][1] >= began + 0.09, (began, watch.episodes)


def test_memory_growth_is_measured_after_the_first_cycle():
    watch = MemoryWatch({"me": os.getpid()})
    watch.samples["me"] = [(100.0, 100 * 2**20), (101.0, 100 * 2**20), (102.0, 103 * 2**20), (103.0, 102 * 2**20)]
    m = watch.summary(started_wall=100.0, time_scale=10.0, first_cycle_s=10.0)["processes"]["me"]
    assert m["first_cycle_MB"] == 100.0 and m["max_after_first_cycle_MB"] == 103.0 and m["growth_pct"] == 3.0
    assert "growth_pct" not in watch.summary(100.0, 10.0, None)["processes"]["me"]


def test_scheduling_classes_parse_and_refuse_in_one_line():
    assert parse_scheduling_class("other") == SchedulingClass()
    assert parse_scheduling_class("FIFO:10") == SchedulingClass("fifo", 10)
    assert str(parse_scheduling_class("rr:3")) == "rr:3"
    for bad in ("fifo", "fifo:x", "idle:1", "fifo:-1"):
        with pytest.raises(SchedulingClassError, match="expected other, fifo:N or rr:N"):
            parse_scheduling_class(bad)
    if hasattr(os, "sched_get_priority_max"):
        with pytest.raises(SchedulingClassError, match="must lie in"):
            SchedulingClass("fifo", 1000).check_permitted()


def test_safe_state_events_are_put_down_to_the_stall_that_preceded_them():
    stalls = [[10.0, 10.01, 5.0], [50.0, 50.0, 0.5]]       # 5 ms wall at 10x = 5 HCU cycles; 0.5 ms: too short
    waits = [[80.0, 80.1, 3.0]]
    events = [[10.05, 10.1], [50.03, 50.04], [80.12, 80.2], [200.0, 200.01]]
    freezes = [[199.98, 199.99, 2.0]]                          # a CPU lost to every task for 2 ms wall
    c = explain_safe_states(events, stalls, [], waits, 0.01, 10.0, duration_s=1000.0, min_cycles=1.0,
                            machine_freezes=freezes)
    assert c["by_chance_pct"] < 1.0
    del c["by_chance_pct"]
    assert c == {"events": 4, "after_plant_stall": 1, "after_relay_cpu_wait": 0, "after_hcu_cpu_wait": 1,
                 "after_machine_freeze": 1, "unexplained": 1, "min_stretch_ms": 1.0}
    assert explain_safe_states(events, stalls, [], waits, 0.01, 10.0)["after_plant_stall"] == 1   # 2 cycles: 2 ms


def test_a_starved_hcu_is_named_only_beyond_the_limit():
    assert hcu_starved([("s", [(1.0, 1.2, 3.9)])], 5.0, 2.0, 0.01) is None       # limit 4 ms at 5x
    line = hcu_starved([("s", [(1.0, 1.2, 3.9)]), ("t", [(2.0, 2.5, 12.5)])], 5.0, 2.0, 0.01)
    assert line.startswith("inconclusive: the HCU under test waited 12.5 ms") and "scenario t" in line


def test_stream_percentiles_stay_within_a_bin_in_bounded_memory():
    from isg_hil.realtime.quantiles import StreamQuantiles

    x = np.random.default_rng(1).lognormal(-9, 1.5, 200_000)
    q = StreamQuantiles(buffer=4096, keep_recent=100)
    for v in x:
        q.add(v)
    assert q.count == x.size and q.max == x.max() and q._buffer.size == 4096
    for got, want in zip(q.percentiles([50, 99]), np.percentile(x, [50, 99])):
        assert abs(got / want - 1) < 0.02, (got, want)
    assert np.array_equal(q.recent(100), x[-100:])
    exact = StreamQuantiles()
    for v in x[:1000]:
        exact.add(v)
    assert exact.percentiles([50]) == [float(np.percentile(x[:1000], 50))]     # all buffered: exact


def test_the_message_book_counts_periods_exactly_without_keeping_every_frame():
    from isg_hil.shell.common import MessageBook

    book = MessageBook(["A"], [0.010])
    t = 0.0
    for k in range(10_000):
        t += 0.010 if k % 50 else 0.014                   # 2 % of the periods 14 ms
        book.sent([0], round(t, 3), t)
    s = book.summary()["A"]
    assert s["sent"] == 10_000 and s["period_ms_median"] == 10.0 and s["period_ms_p99"] == 14.0
    assert len(book.recent("A")) == 21 and len(book.periods_us[0]) <= 3
    assert book.period_errors()["A"]["max"] == 4.0 and book.period_errors()["A"]["p50"] == 0.0


def test_the_message_book_folds_to_what_counting_frame_by_frame_gives():
    """Random events of three messages (two sent, one received), some in one call, across many
    folds and a restart of the wall periods: the counts, periods, period errors and recent times
    are those of a book that counts each frame as it comes."""
    from collections import Counter, deque

    from isg_hil.shell.common import MessageBook

    rng = np.random.default_rng(3)
    names, cycle_s, scale = ["S1", "S2", "R"], [0.01, 0.1, 0.01], 3.0
    book = MessageBook(names, cycle_s, scale)
    last, last_wall = {}, {}
    periods, errors = [Counter() for _ in names], [Counter() for _ in names]
    recent = [deque(maxlen=MessageBook.RECENT) for _ in names]
    sent, received = [0, 0, 0], [0, 0, 0]
    t = wall = 0.0
    for k in range(5000):
        t += int(rng.integers(1, 12)) * 0.001
        wall += t / scale * float(rng.uniform(0.9, 1.1)) * 0.001
        if k == 2500:
            book.restart_wall()
            last_wall.clear()
        if rng.random() < 0.3:
            book.received(2, t)
            received[2] += 1
            events = [(2, None)]
        else:
            due = [m for m in (0, 1) if rng.random() < 0.7] or [0]
            book.sent(due, t, wall)
            events = [(m, wall) for m in due]
        for m, w in events:
            if m in last:
                periods[m][round((t - last[m]) * 1e6)] += 1
            last[m] = t
            recent[m].append(t)
            if w is not None:
                sent[m] += 1
                if m in last_wall:
                    errors[m][round(abs((w - last_wall[m]) * scale - cycle_s[m]) * 1e6)] += 1
                last_wall[m] = w
    summary = book.summary()
    assert [summary[n]["sent"] for n in names] == sent and [summary[n]["received"] for n in names] == received
    assert book.periods_us == periods and book.period_error_us == errors
    assert [list(book.recent(n)) for n in names] == [list(r) for r in recent]


def test_memory_after_the_run_is_not_counted_as_growth():
    watch = MemoryWatch({"me": os.getpid()})
    watch.samples["me"] = [(100.0, 100 * 2**20), (101.0, 100 * 2**20), (102.0, 101 * 2**20), (103.5, 150 * 2**20)]
    m = watch.summary(100.0, 10.0, 10.0, end_wall=103.0)["processes"]["me"]
    assert m["growth_pct"] == 1.0 and m["after_run_MB"] == 150.0 and m["max_MB"] == 101.0


def test_a_relay_that_waited_for_a_cpu_is_a_bench_overrun():
    from isg_hil.testing.plugin import bench_overrun

    clean = [("s", {"bus": {"bench_stalls": [[1.0, 1.0, 3.0]]}})]
    assert bench_overrun(clean, 5.0, 2.0, 0.01) is None                                  # 3 ms < 4 ms at 5x
    line = bench_overrun(clean, 5.0, 2.0, 0.01, relay_waits=[("s", [(2.0, 2.1, 6.5)])])
    assert line.startswith("inconclusive: the bench overran by 6.5 ms at t = 2.00 s") and "relay" in line


def test_a_machine_freeze_as_long_as_the_limit_is_a_bench_overrun():
    """A CPU lost to every task stops the HCU under test with the bench, and no run-queue wait shows it."""
    from isg_hil.testing.plugin import bench_overrun

    clean = [("s", {"bus": {"bench_stalls": []}})]
    assert bench_overrun(clean, 3.0, 2.0, 0.01, machine_freezes=[("s", [[5.0, 5.01, 6.0]])]) is None   # < 6.7 ms
    line = bench_overrun(clean, 3.0, 2.0, 0.01, machine_freezes=[("s", [[5.0, 5.03, 9.5]])])
    assert line.startswith("inconclusive: the bench overran by 9.5 ms at t = 5.00 s") and "lost to every task" in line


def test_a_run_whose_plant_did_not_keep_the_time_scale_says_so():
    from isg_hil.realtime.loop import kept_time
    from isg_hil.rundir import _bus_rows

    held = {"steps": 1_180_010, "events": 1_014_810, "deadline_misses": 12_487, "jitter_us_max": 5_700.0}
    lost = {"steps": 1_180_010, "events": 1_014_810, "deadline_misses": 1_066_613 - 165_200, "jitter_us_max": 1_020_245.0}
    assert kept_time(held) and not kept_time(lost)
    bus = {"time_scale": 10.0, "interface": "embedded", "timeouts": 24, "safe_state_s": 2.53, "e2e_errors": 0,
           "safe_state_events": [[45.61, 45.66]], "bench_stalls": [[5.8, 361.5, 1020.2]], "loop": lost}
    rows = dict(_bus_rows(bus))
    assert rows["plant loop deadline misses"] == "901413 of 1014810 wakes (88.8 %), worst 1020.2 ms late"
    assert rows["bench kept the time scale"].startswith("NO: not a real-time result")
    assert dict(_bus_rows({**bus, "loop": held}))["bench kept the time scale"] == "yes"
    assert "cycles the bench started a cycle late" not in rows
    late = dict(_bus_rows({**bus, "late_cycles": 4}))["cycles the bench started a cycle late"]
    assert late == "4 (not counted by the command timeouts)"


@pytest.mark.skipif(not __import__("isg_hil.realtime.freeze", fromlist=["permitted"]).permitted(),
                    reason="the freeze probes need SCHED_FIFO 99 (root or RLIMIT_RTPRIO)")
def test_a_probe_that_could_not_run_for_50_ms_reports_a_freeze_of_that_length(tmp_path):
    """SIGSTOP stands in for a host that takes the probe's CPU away: the probe wakes 50 ms late."""
    import signal

    from isg_hil.realtime.freeze import FreezeProbes

    probes = FreezeProbes(tmp_path, min_ms=5.0)
    try:
        time.sleep(0.3)
        victim = probes.processes[0]
        os.kill(victim.pid, signal.SIGSTOP)
        time.sleep(0.05)
        os.kill(victim.pid, signal.SIGCONT)
        time.sleep(0.3)
        so_far = [e for e in probes.seen() if e[2] >= 40.0]
    finally:
        seen = probes.stop()
    long = [e for e in seen if e[2] >= 40.0]
    assert len(long) == 1 and long[0][2] < 200.0, seen
    assert so_far == long                          # seen while the probes ran, as the harness reads them
    # the episode begins at the wake before the freeze: up to one probe period before the wake was due
    from isg_hil.realtime.freeze import PERIOD_S
    assert long[0][2] / 1e3 - 1e-3 <= long[0][1] - long[0][0] <= long[0][2] / 1e3 + PERIOD_S + 1e-3, long
    assert not list(tmp_path.glob("freeze-*.json"))                 # read and removed


def test_a_probe_that_costs_its_cpu_too_much_gives_up_rather_than_starve_the_bench(monkeypatch):
    from isg_hil.realtime import freeze

    monkeypatch.setattr(freeze, "MAX_CPU_SHARE", 0.0)          # any cost is too much: as in a slow guest
    until = time.monotonic() + 3.0
    assert freeze.probe(0, 5.0, lambda: time.monotonic() > until) is None   # gave up, returned no episodes


def test_the_host_s_steal_is_the_share_of_all_cpu_time_it_took(tmp_path, monkeypatch):
    from isg_hil.realtime import cpu

    stat = tmp_path / "stat"
    monkeypatch.setattr(cpu, "PROC_STAT", stat)
    stat.write_text("cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 1 2 3\n")
    clock = cpu.CpuClock()
    clock.start()
    stat.write_text("cpu  200 0 100 1495 10 0 10 185 0 0\ncpu0 1 2 3\n")     # 1000 ticks more, 150 stolen
    clock.stop()
    assert clock.steal_pct == 15.0 and clock.used["plant"] >= 0.0
    stat.write_text("no such line\n")
    clock.start()
    clock.stop()
    assert clock.steal_pct is None                                           # said as unknown, not as 0


def test_the_result_table_says_whether_this_run_failed_each_dtc():
    """The HCU's fault memory outlives a run: a DTC confirmed in an earlier run is shown as such."""
    from isg_hil.rundir import _bus_rows

    dtcs = [{"dtc": "U0100-87", "status": 0x28, "bits": ["confirmedDTC", "testFailedSinceLastClear"]},
            {"dtc": "U0111-87", "status": 0x2F, "bits": ["testFailed", "testFailedThisOperationCycle", "pendingDTC",
                                                         "confirmedDTC", "testFailedSinceLastClear"]},
            {"dtc": "U0110-87", "status": 0x2E, "bits": ["testFailedThisOperationCycle", "pendingDTC", "confirmedDTC",
                                                         "testFailedSinceLastClear"]},
            {"dtc": "U0101-87", "status": 0x50, "bits": ["testNotCompletedSinceLastClear"]}]
    bus = {"time_scale": 1.0, "interface": "embedded", "timeouts": 0, "safe_state_s": 0.0, "e2e_errors": 0,
           "safe_state_events": [], "bench_stalls": [], "hcu_dtcs": {"dtcs": dtcs}}
    shown = dict(_bus_rows(bus))["HCU DTCs at the end (read over UDS)"]
    assert shown == ("U0100-87 confirmed (not failed in this run), U0111-87 confirmed (failing now), "
                     "U0110-87 confirmed (failed in this run)")
