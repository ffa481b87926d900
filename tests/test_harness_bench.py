"""The harness tells the bench's errors from the HCU's failures, and judges an HCU that is not ours.

A bench that freezes, a test no attempt could judge at the CI scale, a precondition not met, an HCU
starved of its core: each ends as the verdict that names it (error of the bench, judged at the
fallback scale, inconclusive, error: HCU starved), never as a failure of the HCU. An HCU already on
the bus (`--hcu-external`) is judged, and one written without isg-hil (`tests/hcus/plain_hcu.py`)
passes through the socketcand endpoint. `tests/test_harness.py` proves the other way round: each
deliberately faulty HCU fails the requirement it breaks.
"""

import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from nested_harness import FALLBACK_SCALES, PLAIN, ROOT, SCALE, judged, judged_run, not_judged, run_harness, without_isg_hil

pytestmark = pytest.mark.bus     # the bus lane: processes on a bus in real time (pytest -m bus)

BENCH_STALL_TESTS = """
import pytest

from isg_hil.signals import IsgMode


@pytest.mark.requirement("REQ-FLT-4", "a delay shorter than the timeout causes no reaction")
def test_a_delay_while_the_bench_freezes(bench):
    run = bench.start("steady_50")
    run.view.wait_for("VehicleSpeed", above=47.0, timeout=40.0)
    t0 = run.now()                                    # the view's clock: the bench's own stands still
    with run.fault("delay", "BMS_Status", delay_s=0.015):
        run.inject("bench_pause", pause_s=0.3)        # every status frame stops: the HCU must react
        run.sleep(1.0)
    mcu = run.view.table("HCU_McuCommand", t0, run.now())
    assert (mcu["IsgMode"] == IsgMode.TORQUE).all(), "REQ-FLT-4: the HCU left torque mode"


@pytest.mark.requirement("REQ-COM-1", "command periods match GenMsgCycleTime")
def test_command_periods_while_the_bench_freezes(bench):
    run = bench.start("launch_from_standstill")
    run.sleep(3.0)
    run.inject("bench_pause", pause_s=0.04)
    run.wait_done()
    p = run.view.period("HCU_EmsCommand", t_from=1.0)
    assert p.max_ms < 3 * p.cycle_ms, f"REQ-COM-1: {p}"


@pytest.mark.requirement("REQ-FUN-1", "a launch from standstill follows the driver's gear and reaches 20 km/h")
def test_a_failure_on_the_bus_before_the_bench_freezes(bench):
    run = bench.start("launch_from_standstill")
    run.sleep(1.5)
    seen = run.now() - 0.5                            # evidence that ends well before the freeze below
    run.inject("bench_pause", pause_s=0.3)
    run.sleep(0.5)
    t, v = run.view.series("VehicleSpeed", 0.0, seen)
    run.expect(v.max() >= 50.0, f"REQ-FUN-1: {v.max():.1f} km/h by {seen:.2f} s (50 required: fails on purpose)",
               seen_by=seen)
"""


def two_attempts(tmp_path) -> tuple[str, str]:
    """`--requirements` with harness/requirements.toml but `[bench] attempts = 2`: the tests below
    prove what the harness does after the configured attempts, whatever their number, and each
    attempt they make is one the bench overruns on purpose."""
    text, n = re.subn(r"(?m)^attempts = \d+$", "attempts = 2", (ROOT / "harness" / "requirements.toml").read_text())
    assert n == 1, "harness/requirements.toml has no [bench] attempts line"
    path = tmp_path / "requirements-2-attempts.toml"
    path.write_text(text)
    return "--requirements", str(path)


def test_a_bench_stall_is_an_error_of_the_bench_not_a_failure_of_the_hcu(tmp_path):
    """The bench freezes (fault `bench_pause`, as a stall of the host would freeze it) in every
    attempt. Where that breaks the requirement (the HCU rightly reacts to its silent peers), the
    verdict is an error of the bench after the configured attempts, never a failure of our HCU,
    with the overrun in the message and the JUnit report; where the HCU passes all the same, the
    pass stands and the stall is recorded; where the failure was on the bus before the stall began
    (`run.expect(..., seen_by=)`), it stands too, as a failure, with the stall recorded."""
    tests = tmp_path / "test_bench_stall.py"
    tests.write_text(BENCH_STALL_TESTS)
    proc, junit, _ = run_harness(tmp_path, str(tests), None, extra=two_attempts(tmp_path))
    output = proc.stdout + proc.stderr
    assert proc.returncode == 1, output[-3000:]
    assert "inconclusive: the bench overran by" in output and "none clean" in output, output[-3000:]
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    frozen = cases["test_a_delay_while_the_bench_freezes"]
    assert not list(frozen.iter("failure")), "a bench overrun must not be reported as a failure of the HCU"
    errors = [e.get("message", "") for e in frozen.iter("error")]
    assert errors and "the bench overran by" in errors[0], errors
    properties = {p.get("name"): p.get("value") for p in frozen.iter("property")}
    assert properties.get("attempts") == "2" and "overran" in properties.get("bench_overruns", ""), properties
    passed = cases["test_command_periods_while_the_bench_freezes"]
    assert not list(passed.iter("failure")) and not list(passed.iter("error")), output[-3000:]
    properties = {p.get("name"): p.get("value") for p in passed.iter("property")}
    assert "overran by" in properties.get("bench_overrun_passed", ""), properties
    # the pass stands at its attempt: an attempt is run again only after one that failed while the bench
    # overran (the host can add such an attempt before the pass; each is listed in bench_overruns)
    re_run = properties["bench_overruns"].split(" | ") if properties.get("bench_overruns") else []
    assert properties.get("attempts") == str(1 + len(re_run)), properties
    # a failure already on the bus when the bench froze stands: the freeze could not have caused it
    before = cases["test_a_failure_on_the_bus_before_the_bench_freezes"]
    failures = [f.get("message", "") for f in before.iter("failure")]
    assert failures and "fails on purpose" in failures[0] and not list(before.iter("error")), output[-3000:]
    properties = {p.get("name"): p.get("value") for p in before.iter("property")}
    assert "overran by" in properties.get("bench_overrun_after_evidence", ""), properties


FALLBACK_TESTS = """
import pytest


@pytest.mark.requirement("REQ-COM-1", "command periods match GenMsgCycleTime")
def test_judged_only_at_real_time(bench):
    run = bench.start("launch_from_standstill")
    run.sleep(0.5)
    if bench.time_scale > 1:                       # above real time the bench freezes and the test fails
        run.inject("bench_pause", pause_s=0.3)
        run.sleep(0.5)
        pytest.fail("REQ-COM-1: failed while the bench froze")
"""


def test_a_test_no_attempt_judged_is_judged_at_the_fallback_time_scale(tmp_path):
    """--fallback-time-scale 1: a test whose bench overran in both attempts at 3x (`two_attempts`) is
    run again at 1x, where it passes; the pass stands, with its 3 tries and the scale in the table and JUnit."""
    tests = tmp_path / "test_fallback.py"
    tests.write_text(FALLBACK_TESTS)
    proc, junit, _ = run_harness(tmp_path, str(tests), None, "3", ("--fallback-time-scale", "1", *two_attempts(tmp_path)))
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output[-3000:]
    assert "1 tests: 1 passed, 0 failed" in output and "3 (then 1x)" in output, output[-3000:]
    case = next(ET.parse(junit).getroot().iter("testcase"))
    assert not list(case.iter("failure")) and not list(case.iter("error")), output[-3000:]
    properties = {p.get("name"): p.get("value") for p in case.iter("property")}
    assert properties.get("attempts") == "3" and properties.get("fallback_time_scale") == "1.0", properties
    assert properties["bench_overruns"].count("the bench overran by") == 2, properties


def test_an_unmet_precondition_is_inconclusive_and_named(tmp_path):
    """The base13 variant never puts the ISG in torque mode: the fault tests cannot see a reaction,
    so their verdict is inconclusive (a skip that names the precondition), not a failure."""
    hcu = f"{sys.executable} -m isg_hil.cli hcu --variant base13 --time-scale {SCALE}"
    proc, junit, _ = run_harness(tmp_path, "harness/test_faults.py::test_a_delay_shorter_than_the_timeout_causes_no_reaction",
                                 hcu)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output[-3000:]
    assert "inconclusive: precondition not met in scenario steady_50: the ISG is in torque mode while cruising" in output
    assert "inconclusive" in output and not re.search(r"\b[1-9]\d* failed", output), output[-3000:]
    assert "1 tests: 0 passed, 0 failed, 1 inconclusive" in output                      # the verdict counts
    skipped = [s.get("message", "") for s in ET.parse(junit).getroot().iter("skipped")]
    assert skipped and "inconclusive: precondition not met" in skipped[0], skipped


def test_an_hcu_already_on_the_bus_is_judged_with_hcu_external(tmp_path):
    """--hcu-external: the harness starts no HCU; ours, started by hand on an embedded bus, is used.
    At 1x: this checks the mechanism, not the timing (the harness run at 5x does); five processes
    share the two cores here, and at 2x a 46 ms gap (23 ms of wall time) in the HCU's own send
    times failed REQ-COM-1 once in about fifteen runs (at 4x a 57 ms gap, once in two)."""
    from isg_hil.bus.embedded import start_embedded_bus

    with start_embedded_bus(0) as bus:
        channel = bus.config["channel"]
        hcu = subprocess.Popen([sys.executable, "-m", "isg_hil.cli", "hcu", "--interface", "embedded", "--channel",
                                channel, "--time-scale", "1"], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
        try:
            junit = tmp_path / "junit.xml"
            proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                   "harness/test_commands.py::test_command_periods_match_the_dbc",
                                   "--interface", "embedded", "--channel", channel, "--hcu-external",
                                   "--hcu-knowledge", "ours",      # it is ours: no warm-up to learn its map
                                   "--time-scale", "1", "--harness-out", str(tmp_path / "results"),
                                   "--junitxml", str(junit)], cwd=ROOT, capture_output=True, text=True, timeout=300)
        finally:
            hcu.terminate()
            _, err = hcu.communicate(timeout=10)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert "hcu: " in err and "cycles" in err          # it was our hand-started HCU that answered


def test_an_hcu_starved_of_its_core_is_an_error_not_a_failure(tmp_path):
    """Our (correct) HCU shares CPU 0 with a real-time hog that spins 60 ms of every 500 ms: its
    command frames stop while it waits runnable, REQ-COM-1 is broken on the bus, and the harness
    sees the wait in the HCU's run-queue figure: an error after every attempt ("HCU starved"),
    never a failure. The `stall` fault above (the HCU sleeps 50 ms by itself) still fails."""
    hcu = f"{sys.executable} {ROOT / 'tests' / 'hcus' / 'starved_hcu.py'}"
    proc, junit, _ = judged_run(tmp_path, "harness/test_commands.py::test_command_periods_match_the_dbc", hcu, "starved",
                                two_attempts(tmp_path))
    output = proc.stdout + proc.stderr
    assert proc.returncode == 1, output[-3000:]
    assert "inconclusive: the HCU under test waited" in output and "none clean" in output, output[-3000:]
    assert "starved" in output, output[-3000:]                        # the table: "error: HCU starved"
    case = next(ET.parse(junit).getroot().iter("testcase"))
    assert not list(case.iter("failure")), "a starved HCU must not be reported as failing"
    errors = [e.get("message", "") for e in case.iter("error")]
    assert errors and "for a CPU (runnable, not running)" in errors[0], errors


PLAIN_SELECTION = ["harness/test_commands.py::test_command_periods_match_the_dbc",
                   "harness/test_commands.py::test_command_frames_carry_valid_crcs_and_counters",
                   "harness/test_functions.py::test_launch_from_standstill_reaches_the_target_speed"]


@pytest.fixture(scope="module")
def plain_hcu_runs(tmp_path_factory):
    """Two nested harness runs against the plain HCU through the socketcand endpoint, one after the
    other: the driver told the HCU's description, and told ours. The plain HCU runs in the bench's
    class where that is permitted (`--hcu-priority fifo:10`, as harness/README.md advises for an HCU
    that is a normal process): as a normal task beside two benches it waited up to 144 ms for a CPU. Each runs at the harness's CI scale and again
    at each lower scale of FALLBACK_SCALES while it did not give the verdict its test needs
    (`not_judged`); a run not judged at 1x fails that test (`judged`)."""
    from isg_hil.realtime.schedclass import SchedulingClassError, parse_scheduling_class

    try:                                 # the bench's class where permitted: as a real HCU, a core of its own
        parse_scheduling_class("fifo:10").check_permitted()
        priority = ("--hcu-priority", "fifo:10")
    except SchedulingClassError:
        priority = ()
    done = {}
    for knowledge, selection, needs in (("described", PLAIN_SELECTION, "pass"), ("ours", PLAIN_SELECTION[2:], "failure")):
        spec = str(PLAIN.with_suffix(".toml")) if knowledge == "described" else "ours"
        extra = ("--hcu-via", "socketcand", "--hcu-knowledge", spec, *priority)
        for scale in [SCALE] + [s for s in FALLBACK_SCALES if float(s) < float(SCALE)]:
            where = tmp_path_factory.mktemp(f"plain-{knowledge}-{scale}x")
            proc, junit, _ = run_harness(where, selection, without_isg_hil(PLAIN), scale, extra)
            if not_judged(proc, needs) is None:
                break
        done[knowledge] = (proc, junit)
    return done


@pytest.mark.xdist_group("plain_hcu_runs")       # one worker: the runs are made once
def test_an_hcu_with_only_python_can_passes_through_the_socketcand_endpoint(plain_hcu_runs):
    """An HCU written from the DBC alone (python-can, cantools, can-isotp, udsoncan; isg_hil refused at import) joins the
    embedded bus through python-can's own socketcand client, and passes REQ-COM-1/2 and REQ-FUN-1 (at
    the CI scale, or a lower one where the bench could not judge there), the bench's driver told of its linear pedal map and its regeneration (tests/hcus/plain_hcu.toml)."""
    proc, junit = plain_hcu_runs["described"]
    judged(proc, "pass")
    output = proc.stdout
    assert proc.returncode == 0, output[-3000:]
    assert "3 tests: 3 passed" in output, output[-3000:]
    cases = list(ET.parse(junit).getroot().iter("testcase"))
    assert len(cases) == 3 and not any(list(c.iter("failure")) + list(c.iter("error")) for c in cases)


def test_the_python_can_only_hcu_cannot_import_isg_hil():
    """The isolation the test above relies on: isg_hil is not importable in such a process."""
    probe = subprocess.run(without_isg_hil(ROOT / "tests" / "hcus" / "probe_imports.py").split(), capture_output=True,
                           text=True, timeout=60)
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert probe.stdout.split() == ["can", "cantools", "refused:", "isg_hil"], probe.stdout


@pytest.mark.xdist_group("plain_hcu_runs")       # one worker: the runs are made once
def test_the_driver_told_the_wrong_pedal_map_fails_the_launch_for_the_bench_s_sake(plain_hcu_runs):
    """The same HCU, the bench's driver assuming our pedal map and regeneration (the default): it
    presses too little for the plain HCU's linear map and REQ-FUN-1 fails (measured: 18.8 km/h by
    12 s), which the description file above avoids. The knowledge is an input that matters."""
    proc, _ = plain_hcu_runs["ours"]
    judged(proc, "failure")
    assert proc.returncode == 1 and "REQ-FUN-1: the car reached" in proc.stdout, proc.stdout[-3000:]
