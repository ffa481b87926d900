"""Requirements on regenerative braking and coasting (REG3, section 3 of the paper)."""

import numpy as np
import pytest

from isg_hil.signals import EngineMode, EngineState, IsgMode
from isg_hil.testing.checks import envelope, first_time, value_at


def regen_samples(run, t_from, t_to):
    """(engine speed rpm, ISG torque request N m, brake travel %, brake switch) of the REGEN frames
    in a window, each command matched with the latest chassis and EMS status before it."""
    mcu = run.view.table("HCU_McuCommand", t_from, t_to)
    regen = mcu["IsgMode"] == IsgMode.REGEN
    t = mcu["t"][regen]
    return (value_at(run.view, "EngineSpeed", t), mcu["IsgTorqueRequest"][regen],
            value_at(run.view, "BrakePedal", t), value_at(run.view, "BrakeSwitch", t))


@pytest.mark.requirement("REQ-REG-1", "under REG3 the regenerative torque depends on the brake switch, not on the pedal travel")
def test_reg3_regenerative_torque_does_not_depend_on_brake_pedal_travel(bench, requirements):
    run = bench.start("regen_brake_travel")
    run.wait_done()
    r = requirements["regen"]
    light = regen_samples(run, 28.3, 32.0)       # 5 % travel (the first 0.3 s: the pedal lag)
    firm = regen_samples(run, 44.3, 45.0)        # 25 % travel
    for name, (_, _, travel, switch) in (("light", light), ("firm", firm)):
        run.require(travel.size > 20 and (switch == 1).all(),
                    f"the {name} brake application gives more than 20 REGEN frames with the brake switch on "
                    f"(it gave {travel.size})")
    bins = np.arange(0.0, 8000.0, r["speed_bin_rpm"])
    compared = 0
    for lo, hi in zip(bins[:-1], bins[1:]):
        a = light[1][(light[0] >= lo) & (light[0] < hi)]
        b = firm[1][(firm[0] >= lo) & (firm[0] < hi)]
        if a.size < 2 or b.size < 2:
            continue
        compared += 1
        ta, tb = np.median(a), np.median(b)
        allowed = max(r["independence_Nm"], r["independence_share"] * max(abs(ta), abs(tb)))
        assert abs(ta - tb) <= allowed, (
            f"REQ-REG-1: at {lo:.0f}-{hi:.0f} rpm the regenerative torque was {ta:.1f} N m at "
            f"{np.median(light[2]):.0f} % brake travel and {tb:.1f} N m at {np.median(firm[2]):.0f} % "
            f"(allowed difference {allowed:.1f} N m)")
    run.require(compared >= 3, f"3 engine-speed bins seen in both brake applications (seen: {compared})")


@pytest.mark.requirement("REQ-REG-2", "hard braking: regeneration fades out before the engine could stall")
def test_hard_braking_fades_regen_out_and_never_stalls_the_engine(bench, requirements):
    run = bench.start("hard_braking")
    summary = run.wait_done()
    r = requirements["regen"]
    speed, torque, travel, _ = regen_samples(run, 0.0, 35.0)
    run.require((travel > 20.0).any(), "a hard brake application (over 20 % travel) during regeneration")
    # the HCU answers the engine speed it last heard: judge each command against the highest engine
    # speed of the last limit_age_s (as REQ-TRQ-1 does for the torque limits)
    mcu = run.view.table("HCU_McuCommand", 0.0, 35.0)
    regen_t = mcu["t"][mcu["IsgMode"] == IsgMode.REGEN]
    _, speed = envelope(run.view, "EngineSpeed", regen_t, requirements["torque"]["limit_age_s"])
    low = speed < r["fade_out_rpm"]
    assert not (low & (torque < -0.05)).any(), (
        f"REQ-REG-2: regenerative torque {torque[low].min():.1f} N m at {speed[low][np.argmin(torque[low])]:.0f} rpm, "
        f"below the fade-out speed {r['fade_out_rpm']:g} rpm")
    ems = run.view.table("EMS_Status", 1.0, 35.0)
    moving = value_at(run.view, "VehicleSpeed", ems["t"]) > 1.0
    stopped = moving & (ems["EngineState"] == EngineState.STOPPED)
    assert not stopped.any(), f"REQ-REG-2: the engine stopped while the car was moving, at {ems['t'][stopped][0]:.2f} s"
    assert summary["engine_stalls"] == 0, f"REQ-REG-2: the engine stalled {summary['engine_stalls']} times"


@pytest.mark.requirement("REQ-REG-3", "coasting in gear: fuel cut, and the ISG never motors")
def test_coasting_in_gear_cuts_fuel_and_never_motors_the_isg(bench):
    run = bench.start("coast_down")
    run.wait_done()
    # coasting from the first APS frame with the gas at 0 (the driver's foot lifts through its
    # lag, from a travel that depends on the HCU's pedal map), plus two HCU cycles to answer
    t_aps, alpha = run.view.series("AccelPedal", 28.0, 40.0)
    released = first_time(t_aps, alpha == 0.0)
    run.require(released is not None and released < 30.0, "the gas pedal at 0 on the bus by 30 s")
    start = max(28.5, released + 0.02)
    ems = run.view.table("HCU_EmsCommand", start, 40.0)
    mcu = run.view.table("HCU_McuCommand", start, 40.0)
    rpm = value_at(run.view, "EngineSpeed", ems["t"])
    fast = rpm > 1500.0
    run.require(fast.sum() > 100, "the engine above 1500 rpm while coasting (100 frames or more)")
    assert (ems["EngineMode"][fast] == EngineMode.FUEL_CUT).all(), (
        f"REQ-REG-3: no fuel cut in {(ems['EngineMode'][fast] != EngineMode.FUEL_CUT).sum()} frames while coasting above 1500 rpm")
    assert (mcu["IsgTorqueRequest"] <= 0.0).all(), (
        f"REQ-REG-3: the ISG was asked to motor ({mcu['IsgTorqueRequest'].max():.1f} N m) while coasting")
