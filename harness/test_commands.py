"""Requirements on the HCU's command frames: timing, E2E protection, torque within the limits."""

import numpy as np
import pytest

from isg_hil.signals import EngineMode, IsgMode
from isg_hil.testing.checks import envelope, first_time

COMMANDS = ("HCU_EmsCommand", "HCU_McuCommand", "HCU_TcuCommand", "HCU_BmsCommand")


@pytest.mark.requirement("REQ-COM-1", "command periods match GenMsgCycleTime")
def test_command_periods_match_the_dbc(bench, requirements):
    run = bench.start("launch_from_standstill")
    run.wait_done()
    limits = requirements["periods"]
    for message in COMMANDS:
        p = run.view.period(message, t_from=1.0, t_to=run.duration_s)    # the scenario, as the bench watches it
        assert p.frames > 100, f"REQ-COM-1: {message}: only {p.frames} frames seen"
        assert p.within(limits["tolerance"]), f"REQ-COM-1: {p} is off by more than {limits['tolerance']:.0%}"
        timeout_ms = limits["max_gap_cycles"] * p.cycle_ms
        run.expect(p.max_ms < timeout_ms,
                   f"REQ-COM-1: {p}: a gap reaches the receivers' timeout ({limits['max_gap_cycles']:g} cycles)",
                   seen_by=p.first_gap_seen(timeout_ms))


@pytest.mark.requirement("REQ-COM-2", "command frames carry valid CRCs and alive counters")
def test_command_frames_carry_valid_crcs_and_counters(bench):
    """E2E protection only. Missing frames are REQ-COM-1's, judged on the HCU's own send times:
    the plant's timeout counter also counts the bench's own overruns (a plant step late by a few
    milliseconds at 5x is several cycles), which are not the HCU's fault."""
    run = bench.start("launch_from_standstill")
    summary = run.wait_done()
    for message in COMMANDS:
        sup = run.view.supervision(message)
        frames = run.view.frames(message)
        first_bad = first_time(frames["times"], ~frames["valid"])      # the first frame the view rejected
        run.expect(sup.crc_errors == 0, f"REQ-COM-2: {message}: {sup.crc_errors} frames with a wrong CRC",
                   seen_by=first_bad)
        run.expect(sup.counter_errors == 0, f"REQ-COM-2: {message}: {sup.counter_errors} frames with a repeated counter",
                   seen_by=first_bad)
        run.expect(sup.length_errors == 0, f"REQ-COM-2: {message}: {sup.length_errors} frames of the wrong length",
                   seen_by=first_bad)
    assert summary["bus"]["e2e_errors"] == 0, (
        f"REQ-COM-2: the plant-side ECUs counted {summary['bus']['e2e_errors']} E2E errors")


@pytest.mark.requirement("REQ-TRQ-1", "torque requests stay within the limits the EMS and MCU report")
def test_torque_requests_stay_within_the_reported_limits(bench, requirements):
    run = bench.start("nedc_two_ece_hills")
    run.wait_done()
    view, tol, age = run.view, requirements["torque"]["tolerance_Nm"], requirements["torque"]["limit_age_s"]

    end = run.duration_s
    ems = view.table("HCU_EmsCommand", 0.5, end)
    t, request = ems["t"], ems["EngineTorqueRequest"]
    torque_mode = ems["EngineMode"] == EngineMode.TORQUE
    _, t_max = envelope(view, "EngineTorqueMax", t, age)
    t_min, _ = envelope(view, "EngineTorqueMin", t, age)
    over = torque_mode & (request > t_max + tol)
    under = torque_mode & (request < t_min - tol)
    assert torque_mode.sum() > 1000, "REQ-TRQ-1: the engine was hardly ever in torque mode: nothing was checked"
    assert not over.any(), (f"REQ-TRQ-1: EngineTorqueRequest above EngineTorqueMax in {over.sum()} frames, "
                            f"first at {t[over][0]:.2f} s: {request[over][0]:.2f} > {t_max[over][0]:.2f} N m")
    assert not under.any(), (f"REQ-TRQ-1: EngineTorqueRequest below EngineTorqueMin in {under.sum()} frames, "
                             f"first at {t[under][0]:.2f} s: {request[under][0]:.2f} < {t_min[under][0]:.2f} N m")

    mcu = view.table("HCU_McuCommand", 0.5, end)
    t, isg = mcu["t"], mcu["IsgTorqueRequest"]
    active = (mcu["IsgMode"] == IsgMode.TORQUE) | (mcu["IsgMode"] == IsgMode.REGEN)
    _, motor = envelope(view, "IsgMotorLimit", t, age)
    _, generator = envelope(view, "IsgGeneratorLimit", t, age)
    assert (active & (np.abs(isg) > 1.0)).sum() > 100, "REQ-TRQ-1: the ISG was hardly used: nothing was checked"
    over = active & (isg > motor + tol)
    under = active & (isg < -generator - tol)
    assert not over.any(), (f"REQ-TRQ-1: IsgTorqueRequest above IsgMotorLimit in {over.sum()} frames, "
                            f"first at {t[over][0]:.2f} s: {isg[over][0]:.2f} > {motor[over][0]:.2f} N m")
    assert not under.any(), (f"REQ-TRQ-1: IsgTorqueRequest beyond IsgGeneratorLimit in {under.sum()} frames, "
                             f"first at {t[under][0]:.2f} s: {isg[under][0]:.2f} < -{generator[under][0]:.2f} N m")
