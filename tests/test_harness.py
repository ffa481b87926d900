"""The harness judges an HCU: each deliberately faulty HCU fails the requirement it breaks.

Each case runs the harness test of that requirement (`pytest harness/...`) against
`tests/hcus/faulty_hcu.py --fault NAME` and checks that it fails, that the failure names the
requirement, that the JUnit report says so and that the failing test's trace was kept.
"""

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.bus     # the bus lane: processes on a bus in real time (pytest -m bus)

ROOT = Path(__file__).resolve().parents[1]
FAULTY = ROOT / "tests" / "hcus" / "faulty_hcu.py"
# time scale of these nested harness runs (the one CI runs the harness at); a run that did not judge
# what its case needs is run again at each lower scale of FALLBACK_SCALES, so that no proof silently
# does not count (`judged_run`); ISG_HIL_NESTED_TIME_SCALE=1 runs them at real time (harness/README.md
# quotes such a run)
SCALE = os.environ.get("ISG_HIL_NESTED_TIME_SCALE", "3")
FALLBACK_SCALES = ("2", "1")
# the plugin's last line: how many tests of the nested run ended in each verdict
TALLY = re.compile(r"isg-hil harness: \d+ tests: (\d+) passed, (\d+) failed, (\d+) inconclusive, "
                   r"(\d+) error \(bench overran\), (\d+) error \(HCU starved\)")

CASES = {
    "ignore_soc_window": ("harness/test_soc.py::test_soc_stays_inside_its_window[soc_low]", "REQ-SOC-1", "SoC fell to"),
    "frozen_counter": ("harness/test_commands.py::test_command_frames_carry_valid_crcs_and_counters", "REQ-COM-2",
                       "repeated counter"),
    "bad_crc": ("harness/test_commands.py::test_command_frames_carry_valid_crcs_and_counters", "REQ-COM-2",
                "wrong CRC"),
    "regen_from_pedal_travel": ("harness/test_regen.py::test_reg3_regenerative_torque_does_not_depend_on_brake_pedal_travel",
                                "REQ-REG-1", "brake travel"),
    "slow_cycle": ("harness/test_commands.py::test_command_periods_match_the_dbc", "REQ-COM-1", "is off by more than"),
    "stall": ("harness/test_commands.py::test_command_periods_match_the_dbc", "REQ-COM-1",
              "a gap reaches the receivers' timeout"),
    "dtc_never_confirmed": ("harness/test_diagnostics.py::test_a_silent_peer_sets_its_dtc[BMS_Status]", "REQ-DIA-2",
                            "not confirmed"),
    "dtc_without_debounce": ("harness/test_diagnostics.py::test_a_silent_peer_sets_its_dtc[BMS_Status]", "REQ-DIA-2",
                             "no debounce"),
    "clear_kept": ("harness/test_diagnostics.py::test_clear_removes_a_dtc_until_the_fault_returns", "REQ-DIA-4",
                   "still held after 0x14"),
}


def not_judged(proc, needs: str) -> str | None:
    """Why a nested run did not give the verdict its case `needs`, or None.

    - "failure" (a proof): a run without a failure that ended inconclusive or in a bench error has
      not shown the fault (a faulty HCU without debounce sets its DTC at a late frame of a loaded
      host, before the fault the test injects: a precondition not met);
    - "pass": a run that ended in a bench error has not shown the HCU passing;
    - "starved": the bench itself overran, so the HCU's starvation was not what ended the run."""
    tally = TALLY.search(proc.stdout)
    if tally is None:
        return None                         # no harness summary: the assertions report the run as it is
    passed, failed, inconclusive, overran, starved = map(int, tally.groups())
    if needs == "failure" and not failed and (inconclusive or overran or starved):
        return f"{inconclusive} inconclusive, {overran + starved} bench error(s), no failure"
    if needs == "pass" and (overran or starved):
        return f"{overran + starved} bench error(s)"
    if needs == "starved" and overran:
        return f"{overran} bench overrun error(s)"
    return None


def judged(proc, needs: str):
    """A nested run that did not judge fails the test that needed its verdict, with the reason."""
    why = not_judged(proc, needs)
    if why is not None:
        pytest.fail(f"the nested harness run did not judge the HCU ({why}), also at the lowest time scale: "
                    f"the proof was not made\n{proc.stdout[-2000:]}")
    return proc


def judged_run(tmp_path, selection, hcu_cmd, needs: str, extra=(), knowledge="ours", scale=SCALE, timeout_s=600):
    """`run_harness` at `scale`, and again at each lower scale of FALLBACK_SCALES while it did not give the
    verdict it `needs` (`not_judged`: a loaded host); the first run that did is returned, else the test fails."""
    scales = [scale] + [s for s in FALLBACK_SCALES if float(s) < float(scale)]
    for scale in scales:
        where = tmp_path / f"at-{scale}x"
        where.mkdir()
        proc, junit, out = run_harness(where, selection, hcu_cmd, scale, extra, knowledge, timeout_s)
        if not_judged(proc, needs) is None:
            return proc, junit, out
    judged(proc, needs)


def run_harness(tmp_path, selection, hcu_cmd, scale=SCALE, extra=(), knowledge="ours", timeout_s=600):
    """A nested harness run; with `hcu_cmd` the bench's driver is told `knowledge` (ours: our HCU
    with one fault has our pedal map), or None: the harness's default for an HCU not ours (learn)."""
    junit = tmp_path / "junit.xml"
    out = tmp_path / "results"
    selections = [selection] if isinstance(selection, str) else list(selection)
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *selections, "--time-scale", scale,
               "--harness-out", str(out), "--junitxml", str(junit), *extra]
    if hcu_cmd:
        command += ["--hcu-cmd", hcu_cmd]
        if knowledge is not None and "--hcu-knowledge" not in extra:
            command += ["--hcu-knowledge", knowledge]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    return proc, junit, out


@pytest.mark.parametrize("fault", sorted(CASES))
def test_a_faulty_hcu_fails_the_requirement_it_breaks(tmp_path, fault):
    selection, requirement, words = CASES[fault]
    proc, junit, out = judged_run(tmp_path, selection, f"{sys.executable} {FAULTY} --fault {fault}", "failure")
    output = proc.stdout + proc.stderr
    assert proc.returncode == 1, output[-3000:]
    assert f"{requirement}:" in output and words in output, output[-3000:]
    assert f"broken: requirement {requirement}" in output
    cases = ET.parse(junit).getroot().iter("testcase")
    failures = [f.get("message", "") for case in cases for f in case.iter("failure")]
    assert failures and all(requirement in m for m in failures), failures
    traces = list(out.rglob("trace.log"))
    assert traces and all(t.stat().st_size > 0 for t in traces)
    assert f"trace kept: {traces[0]}" in output                      # the failure names the file


def test_our_hcu_passes_the_same_requirements(tmp_path):
    """The same selection passes against our HCU, so each failure above is the fault's."""
    selections = sorted({selection for selection, _, _ in CASES.values()})
    proc, junit, out = judged_run(tmp_path, selections, None, "pass")
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert not list(out.rglob("trace.log")), "passing tests must not keep their traces"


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
"""


def test_a_bench_stall_is_an_error_of_the_bench_not_a_failure_of_the_hcu(tmp_path):
    """The bench freezes (fault `bench_pause`, as a stall of the host would freeze it) in every
    attempt. Where that breaks the requirement (the HCU rightly reacts to its silent peers), the
    verdict is an error of the bench after the configured attempts, never a failure of our HCU,
    with the overrun in the message and the JUnit report; where the HCU passes all the same, the
    pass stands and the stall is recorded."""
    tests = tmp_path / "test_bench_stall.py"
    tests.write_text(BENCH_STALL_TESTS)
    proc, junit, _ = run_harness(tmp_path, str(tests), None)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 1, output[-3000:]
    assert "inconclusive: the bench overran by" in output and "none clean" in output, output[-3000:]
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    frozen = cases["test_a_delay_while_the_bench_freezes"]
    assert not list(frozen.iter("failure")), "a bench overrun must not be reported as a failure of the HCU"
    errors = [e.get("message", "") for e in frozen.iter("error")]
    assert errors and "the bench overran by" in errors[0], errors
    properties = {p.get("name"): p.get("value") for p in frozen.iter("property")}
    assert properties.get("attempts") == "5" and "overran" in properties.get("bench_overruns", ""), properties
    passed = cases["test_command_periods_while_the_bench_freezes"]
    assert not list(passed.iter("failure")) and not list(passed.iter("error")), output[-3000:]
    properties = {p.get("name"): p.get("value") for p in passed.iter("property")}
    assert "overran by" in properties.get("bench_overrun_passed", ""), properties
    # the pass stands at its attempt: an attempt is run again only after one that failed while the bench
    # overran (the host can add such an attempt before the pass; each is listed in bench_overruns)
    re_run = properties["bench_overruns"].split(" | ") if properties.get("bench_overruns") else []
    assert properties.get("attempts") == str(1 + len(re_run)), properties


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
    proc, junit, _ = judged_run(tmp_path, "harness/test_commands.py::test_command_periods_match_the_dbc", hcu, "starved")
    output = proc.stdout + proc.stderr
    assert proc.returncode == 1, output[-3000:]
    assert "inconclusive: the HCU under test waited" in output and "none clean" in output, output[-3000:]
    assert "starved" in output, output[-3000:]                        # the table: "error: HCU starved"
    case = next(ET.parse(junit).getroot().iter("testcase"))
    assert not list(case.iter("failure")), "a starved HCU must not be reported as failing"
    errors = [e.get("message", "") for e in case.iter("error")]
    assert errors and "for a CPU (runnable, not running)" in errors[0], errors


PLAIN = ROOT / "tests" / "hcus" / "plain_hcu.py"
PLAIN_SELECTION = ["harness/test_commands.py::test_command_periods_match_the_dbc",
                   "harness/test_commands.py::test_command_frames_carry_valid_crcs_and_counters",
                   "harness/test_functions.py::test_launch_from_standstill_reaches_the_target_speed"]


def without_isg_hil(script: Path) -> str:
    """A command that runs `script` as a process with only public libraries would
    (tests/hcus/isolated.py: no isg_hil importable, the environment's PYTHON* variables ignored)."""
    import sysconfig

    return f"{sys.executable} -I -S {ROOT / 'tests' / 'hcus' / 'isolated.py'} {sysconfig.get_paths()['purelib']} {script}"


@pytest.fixture(scope="module")
def plain_hcu_runs(tmp_path_factory):
    """Two nested harness runs at 1x against the plain HCU through the socketcand endpoint, one after
    the other: the driver told the HCU's description, and told ours. Side by side they once failed
    (a 43-45 ms gap of the plain HCU's frames, at normal priority, that no watcher saw), so they no longer share the two cores. At 1x there is no lower scale to fall back to:
    a run its bench could not judge fails the test that needs it (`judged`)."""
    done = {}
    for knowledge, selection in (("described", PLAIN_SELECTION), ("ours", PLAIN_SELECTION[2:])):
        where = tmp_path_factory.mktemp(f"plain-{knowledge}")
        junit, out = where / "junit.xml", where / "results"
        spec = str(PLAIN.with_suffix(".toml")) if knowledge == "described" else "ours"
        command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *selection, "--time-scale", "1",
                   "--harness-out", str(out), "--junitxml", str(junit), "--hcu-cmd", without_isg_hil(PLAIN),
                   "--hcu-via", "socketcand", "--hcu-knowledge", spec]
        proc = subprocess.run(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
        done[knowledge] = (subprocess.CompletedProcess(proc.args, proc.returncode, proc.stdout, ""), junit)
    return done


def test_an_hcu_with_only_python_can_passes_through_the_socketcand_endpoint(plain_hcu_runs):
    """An HCU written from the DBC alone (python-can, cantools, can-isotp, udsoncan; isg_hil refused at import) joins the
    embedded bus through python-can's own socketcand client, and passes REQ-COM-1/2 and REQ-FUN-1 at
    1x, the bench's driver told of its linear pedal map and its regeneration (tests/hcus/plain_hcu.toml)."""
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


def test_the_driver_told_the_wrong_pedal_map_fails_the_launch_for_the_bench_s_sake(plain_hcu_runs):
    """The same HCU, the bench's driver assuming our pedal map and regeneration (the default): it
    presses too little for the plain HCU's linear map and REQ-FUN-1 fails (measured: 18.8 km/h by
    12 s), which the description file above avoids. The knowledge is an input that matters."""
    proc, _ = plain_hcu_runs["ours"]
    judged(proc, "failure")
    assert proc.returncode == 1 and "REQ-FUN-1: the car reached" in proc.stdout, proc.stdout[-3000:]


def verdicts(junit: Path) -> dict[str, str]:
    """Each test of a nested run's JUnit report by node ID: passed, failed, error (the bench's, as the
    plugin reports an attempt that was never clean) or skipped."""
    out = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        node = f"{case.get('classname', '').replace('.', '/')}.py::{case.get('name', '')}"
        out[node] = next((verdict for tag, verdict in (("failure", "failed"), ("error", "error"), ("skipped", "skipped"))
                          if list(case.iter(tag))), "passed")
    return out


def test_the_whole_harness_passes_an_hcu_it_is_not_told_of(tmp_path):
    """The plain HCU (python-can, cantools, can-isotp and udsoncan; isg_hil refused at import) with a
    progressive pedal map (alpha^2.2) and regeneration nobody told the bench, through the socketcand
    endpoint: by default the bench's driver learns it in a warm-up on the NEDC's first ECE-15 and
    starts each bench from there, and every requirement of harness/ passes, its diagnostics too: an
    HCU written from the DBC and harness/requirements.toml alone is judged on what it does, not on
    what the bench assumed of it. The report says what the driver knew. A test the bench could not
    judge (an error: it overran, or this normal-priority HCU waited for a CPU, in every attempt) is
    driven again alone at each lower scale of FALLBACK_SCALES, after its own warm-up; a failure stands."""
    command = f"{without_isg_hil(PLAIN)} --pedal progressive:2.2 --regen1 8 --regen2 35 --regen-min-rpm 1200"
    extra = ("--hcu-via", "socketcand")
    (tmp_path / "at-3x").mkdir()
    proc, junit, out = run_harness(tmp_path / "at-3x", ["harness"], command, "3", extra, None, 1800)
    assert "knew the HCU's pedal map and regeneration as: learned, in a warm-up on nedc_first_ece" in proc.stdout
    warm_up = next(out.glob("warm-up-*"))
    assert "pedal-map and" in next(warm_up.rglob("learned_hcu.toml")).read_text()
    seen = verdicts(junit)
    assert seen and any("test_diagnostics" in node for node in seen), "the diagnostics were not run"
    tried = []
    for scale in FALLBACK_SCALES:
        again = sorted(node for node, v in seen.items() if v == "error")
        if not again:
            break
        tried.append(f"{len(again)} at {scale}x")
        (tmp_path / f"at-{scale}x").mkdir()
        proc, junit, _ = run_harness(tmp_path / f"at-{scale}x", again, command, scale, extra, None, 1800)
        seen.update({node: v for node, v in verdicts(junit).items() if node in again})
    not_passed = {node: v for node, v in seen.items() if v != "passed"}
    assert not not_passed, f"{not_passed} (driven again: {', '.join(tried) or 'none'})\n{proc.stdout[-3000:]}"
