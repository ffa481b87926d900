"""Requirements on the HCU's reaction to faults of its peers and of the bus.

Every fault is injected on the `steady_50` scenario while the car cruises at 50 km/h in 3rd and
the ISG is in torque mode, so that a reaction is visible in the HCU's frames.
"""

import pytest

from isg_hil.signals import IsgMode

FAULT_LENGTH = 50          # frames of the faulty message (0.5 s for a 10 ms message)


def cruise(bench):
    """Start steady_50 and wait until the car cruises with the ISG in torque mode."""
    run = bench.start("steady_50")
    run.view.wait_for("VehicleSpeed", above=47.0, timeout=40.0)
    run.sleep(2.0)
    mcu = run.view.table("HCU_McuCommand", run.now() - 1.0, run.now())
    run.require((mcu["IsgMode"] == IsgMode.TORQUE).mean() > 0.9,
                "the ISG is in torque mode while cruising (else a reaction cannot be seen)")
    return run


def reaction_deadline(run, requirements, peer_cycle_s: float) -> float:
    """Simulated seconds from the fault to the HCU's reaction: the peer's timeout, the HCU's own
    reaction cycles and one more (the cycle that sees it), and 1 ms of measurement slack per unit of
    time scale. The cycles are the DBC's (GenMsgCycleTime)."""
    r, hcu_cycle_s = requirements["reaction"], run.view.contract.hcu_cycle_s
    return (r["timeout_cycles"] * peer_cycle_s + (r["reaction_cycles"] + 1) * hcu_cycle_s
            + 0.001 * run.process.time_scale)


def assert_isg_stopped_and_resumed(run, requirements, handle, message: str, req: str):
    view, r = run.view, requirements["reaction"]
    peer_cycle_s = view.contract.by_name[message].cycle_s
    run.sleep(max(0.0, handle.on_s + FAULT_LENGTH * peer_cycle_s - run.now()) + r["recovery_s"] + 0.3)
    assert handle.off_s is not None, f"{req}: the fault did not end by itself after {FAULT_LENGTH} frames"
    mcu = view.table("HCU_McuCommand", handle.on_s, run.now())
    off = (mcu["IsgMode"] == IsgMode.OFF) & (mcu["IsgTorqueRequest"] == 0.0)
    reacted = mcu["t"][off]
    deadline = reaction_deadline(run, requirements, peer_cycle_s)
    assert reacted.size, f"{req}: the HCU kept commanding the ISG during {handle.fault.describe()}"
    assert reacted[0] - handle.on_s <= deadline, (
        f"{req}: the HCU switched the ISG off {1000 * (reacted[0] - handle.on_s):.0f} ms after "
        f"{handle.fault.describe()} began; required within {1000 * deadline:.0f} ms")
    during = (mcu["t"] > reacted[0]) & (mcu["t"] < handle.off_s)
    assert off[during].all(), f"{req}: the HCU used the ISG again while {handle.fault.describe()} lasted"
    back = (mcu["t"] > handle.off_s) & (mcu["IsgMode"] == IsgMode.TORQUE)
    assert back.any() and mcu["t"][back][0] - handle.off_s <= r["recovery_s"], (
        f"{req}: the HCU did not use the ISG again within {r['recovery_s']:g} s after the fault ended")


@pytest.mark.requirement("REQ-FLT-1", "a silent EMS, MCU or BMS stops the ISG; it resumes when the peer is back")
@pytest.mark.parametrize("message", ["EMS_Status", "MCU_Limits", "BMS_Status"])
def test_a_silent_peer_stops_the_isg_until_it_is_back(bench, requirements, message):
    run = cruise(bench)
    handle = run.inject("drop", message, frames=FAULT_LENGTH)
    assert_isg_stopped_and_resumed(run, requirements, handle, message, "REQ-FLT-1")


@pytest.mark.requirement("REQ-FLT-2", "frames with a wrong CRC or a frozen alive counter count as missing")
@pytest.mark.parametrize("kind,message", [("bad_crc", "MCU_Status"), ("frozen_counter", "BMS_Status")])
def test_corrupt_crcs_and_frozen_counters_of_a_peer_are_not_used(bench, requirements, kind, message):
    run = cruise(bench)
    handle = run.inject(kind, message, frames=FAULT_LENGTH)
    assert_isg_stopped_and_resumed(run, requirements, handle, message, "REQ-FLT-2")


@pytest.mark.requirement("REQ-FLT-3", "implausible values and wrong frame lengths count as missing")
@pytest.mark.parametrize("kind,message,params", [
    ("out_of_range", "BMS_Status", {"signal": "Soc", "value": 120.0}),
    ("wrong_length", "MCU_Limits", {"length": 4}),
])
def test_implausible_values_and_wrong_lengths_are_not_used(bench, requirements, kind, message, params):
    run = cruise(bench)
    handle = run.inject(kind, message, frames=FAULT_LENGTH, **params)
    assert_isg_stopped_and_resumed(run, requirements, handle, message, "REQ-FLT-3")


@pytest.mark.requirement("REQ-FLT-4", "a late peer frame within the timeout causes no reaction")
def test_a_delay_shorter_than_the_timeout_causes_no_reaction(bench):
    run = cruise(bench)
    with run.fault("delay", "BMS_Status", delay_s=0.015) as handle:
        run.sleep(1.0)
    run.sleep(0.2)
    mcu = run.view.table("HCU_McuCommand", handle.on_s, handle.off_s)
    assert handle.frames_affected and handle.frames_affected > 50
    assert (mcu["IsgMode"] == IsgMode.TORQUE).all(), (
        f"REQ-FLT-4: the HCU left torque mode in {(mcu['IsgMode'] != IsgMode.TORQUE).sum()} frames while "
        "BMS_Status came 15 ms late (the timeout is 30 ms)")


@pytest.mark.requirement("REQ-FLT-5", "a flood of unknown IDs does not disturb the HCU's cycle")
def test_a_flood_of_unknown_ids_does_not_disturb_the_hcu(bench, requirements):
    run = cruise(bench)
    with run.fault("flood", rate=3000.0) as handle:
        run.sleep(2.0)
    summary = run.stop()
    limits = requirements["periods"]
    assert handle.frames_affected > 0.5 * 3000 * 2.0 / run.process.time_scale, "the flood did not happen"
    assert run.view.unknown_frames >= handle.frames_affected * 0.99, "the flood frames did not reach the bus"
    for message in ("HCU_EmsCommand", "HCU_McuCommand"):
        p = run.view.period(message, handle.on_s, handle.off_s)
        assert p.within(limits["tolerance"]) and p.max_ms < limits["max_gap_cycles"] * p.cycle_ms, (
            f"REQ-FLT-5: during the flood {p}")
    assert summary["bus"]["timeouts"] == 0, f"REQ-FLT-5: the plant-side ECUs saw {summary['bus']['timeouts']} timeouts"


@pytest.mark.requirement("REQ-FLT-6", "after a lost link to the bench the plant-side ECUs go safe and the HCU recovers")
def test_a_disconnected_hcu_is_detected_by_the_plant_and_recovers(bench, requirements):
    run = cruise(bench)
    with run.fault("disconnect") as handle:
        run.sleep(0.5)
    run.sleep(1.0)
    summary = run.stop()
    bus, r = summary["bus"], requirements["reaction"]
    hcu_cycle_s = run.view.contract.hcu_cycle_s
    deadline = (r["timeout_cycles"] + 1.05) * hcu_cycle_s   # 3 HCU cycles and the cycle that notices it
    entered = [e for e in bus["safe_state_events"] if e[0] >= handle.on_s - 1e-6]
    assert bus["timeouts"] >= 1 and entered, "REQ-FLT-6: the plant-side ECUs did not detect the lost HCU"
    assert entered[0][0] - handle.on_s <= deadline, (
        f"REQ-FLT-6: the safe state began {1000 * (entered[0][0] - handle.on_s):.0f} ms after the link was cut "
        f"(required within {1000 * deadline:.0f} ms)")
    assert entered[0][1] is not None and entered[0][1] - handle.off_s <= r["recovery_s"], (
        "REQ-FLT-6: the plant-side ECUs did not leave their safe state after the link came back")
    assert bus["safe_state_s"] >= 0.3
    # visible on the bus: the bench's status frames stop while the link is cut
    ems = run.view.frames("EMS_Status", handle.on_s + 0.02, handle.off_s - 0.02)
    assert ems["total"] == 0, f"{ems['total']} EMS_Status frames on the bus while the link was cut"
    mcu = run.view.table("HCU_McuCommand", handle.off_s, handle.off_s + r["recovery_s"])
    assert (mcu["IsgMode"] == IsgMode.TORQUE).any(), "REQ-FLT-6: the HCU did not use the ISG again after the link came back"
