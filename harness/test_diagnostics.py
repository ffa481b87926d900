"""Requirements on the HCU's diagnostics over UDS (ISO 14229 on ISO 15765-2): its fault memory as a
tester reads it (0x19), clears it (0x14), and across a restart; its negative responses; its S3 timeout.

The tester is the `uds` fixture (udsoncan over can-isotp, the DBC's diagnostic IDs); the DTC codes
and the time windows are the HCU's specification in `harness/requirements.toml` [diagnostics]. All
tests carry the marker `diagnostics` (`-m "not diagnostics"` leaves them out for an HCU without UDS).
"""

import time

import pytest
import udsoncan

from isg_hil.diag.dtc import CONFIRMED, PENDING, TEST_FAILED, TEST_FAILED_THIS_CYCLE, format_dtc, parse_dtc, status_words

pytestmark = pytest.mark.diagnostics
HELD = TEST_FAILED | PENDING | CONFIRMED          # a DTC with any of these bits is in the memory
ACTIVE_SESSION = 0xF186


def status(uds, code: str, mask: int = 0xFF) -> int:
    """The status byte of DTC `code` as the HCU reports it (0x19 0x02 `mask`); 0 when not listed."""
    return dict(uds.dtcs(mask)).get(parse_dtc(code), 0)


def held(uds) -> list[str]:
    return [f"{format_dtc(n)} ({' '.join(status_words(s))})" for n, s in uds.dtcs(HELD)]


def at(run, t: float) -> None:
    """Let simulated time pass until `t`."""
    run.sleep(max(0.0, t - run.now()))


def wait_answering(uds, timeout_s: float = 60.0) -> None:
    """Until the HCU answers TesterPresent (after a start or a restart)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            uds.client.tester_present()
            return
        except (udsoncan.exceptions.TimeoutException, udsoncan.exceptions.NegativeResponseException):
            if time.monotonic() > deadline:
                raise


def confirmed_within(run, uds, requirements, handle, code: str, window: str, req: str) -> None:
    """DTC `code` is confirmed inside `window` (seconds after the fault began), not before, not after.

    The HCU evaluates a reading somewhere between the request leaving (`sent`, simulated time) and
    its answer arriving (`back`): a reading without the confirmed bit proves the confirmation later
    than `sent`, one with it proves it no later than `back`. The tester reads from the fault's
    start until it sees the DTC confirmed, but sends none that would straddle the earliest bound;
    the mask asks for testFailed or confirmed DTCs only, so the answer is one frame. The
    requirement is broken when a reading proves a bound broken, met when readings prove both
    bounds held; a bench whose readings were too slow to decide (a late answer on a loaded host)
    has not judged the HCU, and the test is run again (`run.too_slow`)."""
    lo, hi = requirements["diagnostics"][window]
    earliest, latest = handle.on_s + lo, handle.on_s + hi
    later_than = None                   # `sent` of the latest reading without the confirmed bit
    sent = run.now()
    while True:
        seen = status(uds, code, TEST_FAILED | CONFIRMED)
        back = run.now()
        if seen & CONFIRMED:
            break
        later_than = sent
        if back < earliest < back + (back - sent):
            at(run, earliest)           # a reading sent now would straddle the bound and prove nothing
        sent = run.now()
        if later_than > latest:
            late = status(uds, code)
            pytest.fail(f"{req}: {code} not confirmed {1000 * hi:.0f} ms after {handle.fault.describe()} began "
                        f"(status 0x{late:02X}: {' '.join(status_words(late)) or 'not stored'}; "
                        f"held: {', '.join(held(uds)) or 'none'})")
    assert not back < earliest, (f"{req}: {code} was confirmed less than {1000 * lo:.0f} ms after "
                                 f"{handle.fault.describe()} began (status 0x{seen:02X}): no debounce")
    assert seen & TEST_FAILED, (f"{req}: {code} confirmed without testFailed while {handle.fault.describe()} "
                                f"lasts (status 0x{seen:02X}: {' '.join(status_words(seen))})")
    if later_than is None or later_than < earliest or back > latest:
        shown = "none" if later_than is None else f"{1000 * (later_than - handle.on_s):.0f} ms"
        run.too_slow(f"the UDS readings did not decide whether {code} was confirmed {1000 * lo:.0f}-"
                     f"{1000 * hi:.0f} ms after the fault began (last reading without it sent at {shown}, "
                     f"the one with it answered at {1000 * (back - handle.on_s):.0f} ms)")


@pytest.mark.requirement("REQ-DIA-1", "a clean run sets no DTC")
def test_a_clean_run_sets_no_dtc(bench, uds):
    run = bench.start("launch_from_standstill")
    wait_answering(uds)
    at(run, run.duration_s - 1.0)
    assert not held(uds), f"REQ-DIA-1: DTCs after a run without faults: {', '.join(held(uds))}"


@pytest.mark.requirement("REQ-DIA-2", "a silent peer sets its lost-communication DTC, confirmed within the debounce time and not before")
@pytest.mark.parametrize("message", ["EMS_Status", "MCU_Status", "TCU_Status", "BMS_Status"])
def test_a_silent_peer_sets_its_dtc(bench, uds, requirements, message):
    run = bench.start("steady_50")
    wait_answering(uds)
    run.sleep(1.0)
    code = requirements["diagnostics"]["lost_communication"][message]
    run.require(not status(uds, code) & HELD, f"{code} is not set before the fault")
    with run.fault("drop", message) as handle:
        confirmed_within(run, uds, requirements, handle, code, "lost_confirm_s", "REQ-DIA-2")


@pytest.mark.requirement("REQ-DIA-3", "frames failing E2E set the peer's invalid-data DTC within the debounce time, not its lost-communication DTC")
@pytest.mark.parametrize("message", ["MCU_Status", "BMS_Status"])
def test_corrupt_frames_set_the_invalid_data_dtc(bench, uds, requirements, message):
    run = bench.start("steady_50")
    wait_answering(uds)
    run.sleep(1.0)
    d = requirements["diagnostics"]
    with run.fault("bad_crc", message) as handle:
        confirmed_within(run, uds, requirements, handle, d["invalid_data"][message], "invalid_confirm_s", "REQ-DIA-3")
        run.sleep(0.3)
        lost = status(uds, d["lost_communication"][message])
        assert not lost & HELD, (f"REQ-DIA-3: {d['lost_communication'][message]} set while {message} frames "
                                 f"kept arriving (corrupt, not missing): status 0x{lost:02X}")


def bms_silent_until_confirmed(bench, uds, requirements, scenario: str):
    """Start `scenario`, then silence BMS_Status for the latest confirmation time of its DTC and a
    little more; the run and the DTC's code."""
    run = bench.start(scenario)
    wait_answering(uds)
    run.sleep(1.0)
    d = requirements["diagnostics"]
    code, hi = d["lost_communication"]["BMS_Status"], d["lost_confirm_s"][1]
    with run.fault("drop", "BMS_Status"):
        run.sleep(hi + 0.05)
    return run, code


@pytest.mark.requirement("REQ-DIA-4", "0x14 clears the fault memory; a DTC returns only if its fault does")
def test_clear_removes_a_dtc_until_the_fault_returns(bench, uds, requirements):
    run, code = bms_silent_until_confirmed(bench, uds, requirements, "steady_50")
    run.require(status(uds, code) & CONFIRMED, f"{code} confirmed after the BMS was silent")
    run.sleep(0.5)
    uds.clear()
    after = status(uds, code)
    assert not after & HELD, f"REQ-DIA-4: {code} still held after 0x14 (status 0x{after:02X})"
    run.sleep(2.0)
    assert not held(uds), f"REQ-DIA-4: DTCs came back without a fault: {', '.join(held(uds))}"
    with run.fault("drop", "BMS_Status") as handle:
        confirmed_within(run, uds, requirements, handle, code, "lost_confirm_s", "REQ-DIA-4")


@pytest.mark.requirement("REQ-DIA-5", "a confirmed DTC survives a killed HCU; the restart begins a new operation cycle")
def test_a_confirmed_dtc_survives_a_restart(bench, uds, requirements):
    run, code = bms_silent_until_confirmed(bench, uds, requirements, "nedc_first_ece")
    run.sleep(0.3)
    before = status(uds, code)
    run.require(before & CONFIRMED, f"{code} confirmed before the restart")
    run.restart_hcu(kill=True)
    wait_answering(uds)
    after = status(uds, code)
    assert after & CONFIRMED, (f"REQ-DIA-5: {code} lost with the killed HCU (status before 0x{before:02X}, "
                               f"after 0x{after:02X})")
    assert not after & TEST_FAILED_THIS_CYCLE, (
        f"REQ-DIA-5: testFailedThisOperationCycle of {code} still set after the restart (0x{after:02X}): "
        "a start must begin a new operation cycle")
    assert after & PENDING, f"REQ-DIA-5: pendingDTC of {code} cleared by the restart (0x{after:02X}), before a clean cycle"


@pytest.mark.requirement("REQ-DIA-6", "negative responses: 0x11 unknown service, 0x13 wrong length, 0x31 unsupported DID")
def test_negative_response_codes(bench, uds, requirements):
    bench.start("launch_from_standstill")
    wait_answering(uds)
    did = int(requirements["diagnostics"]["unsupported_did"])
    for request, nrc, what in [(b"\xba", 0x11, "an unknown service 0xBA"),
                               (b"\x22\xf1", 0x13, "0x22 with half a DID"),
                               (b"\x22" + did.to_bytes(2, "big"), 0x31, f"0x22 of the unsupported DID {did:04X}")]:
        answer = uds.raw(request)
        assert answer == bytes([0x7F, request[0], nrc]), (
            f"REQ-DIA-6: {what}: expected NRC 0x{nrc:02X}, got {answer.hex(' ') if answer else 'no answer'}")


@pytest.mark.requirement("REQ-DIA-7", "the extended session ends after S3 without a request; TesterPresent keeps it")
def test_s3_timeout(bench, uds, requirements):
    bench.start("nedc_first_ece")
    wait_answering(uds)
    s3 = float(requirements["diagnostics"]["s3_s"])
    uds.client.change_session(udsoncan.services.DiagnosticSessionControl.Session.extendedDiagnosticSession)
    for _ in range(3):                              # 1.8 x S3 in all, a TesterPresent every 0.6 S3
        time.sleep(0.6 * s3)
        uds.client.tester_present()
    kept = uds.read(ACTIVE_SESSION)[ACTIVE_SESSION]
    assert kept == 3, f"REQ-DIA-7: the session fell back to {kept} although TesterPresent came every {0.6 * s3:g} s"
    time.sleep(s3 + 0.5)
    fell = uds.read(ACTIVE_SESSION)[ACTIVE_SESSION]
    assert fell == 1, f"REQ-DIA-7: still in session {fell} {s3 + 0.5:g} s after the last request (S3 {s3:g} s)"
