"""The harness judges an HCU: each deliberately faulty HCU fails the requirement it breaks.

Each case runs the harness test of that requirement (`pytest harness/...`) against
`tests/hcus/faulty_hcu.py --fault NAME` and checks that it fails, that the failure names the
requirement, that the JUnit report says so and that the failing test's trace was kept; our HCU
passes the same selection (the harness run of the README's test command, and here in the soak lane). `tests/test_harness_bench.py` proves the other side: what the bench
could not judge is never a failure of the HCU.
"""

import sys
import xml.etree.ElementTree as ET

import pytest
from nested_harness import ROOT, judged_run

FAULTY = ROOT / "tests" / "hcus" / "faulty_hcu.py"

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


@pytest.mark.bus                 # the bus lane: processes on a bus in real time (pytest -m bus)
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


@pytest.mark.soak
def test_our_hcu_passes_the_same_requirements(tmp_path):
    """The same selection passes against our HCU, so each failure above is the fault's.

    In the soak lane: the README's test command runs the whole harness against our HCU after the
    bus lane, which judges this selection and every other test; this nested run was a second
    judgement of the same tests (67 s of a bus-lane worker)."""
    selections = sorted({selection for selection, _, _ in CASES.values()})
    proc, junit, out = judged_run(tmp_path, selections, None, "pass")
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    assert not list(out.rglob("trace.log")), "passing tests must not keep their traces"
