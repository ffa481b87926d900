"""Requirements on the hybrid functions: launch, stop-start, and driving with the battery disconnected."""

import pytest

from isg_hil.signals import EngineMode, EngineState, IsgMode
from isg_hil.testing.checks import first_time, value_at


@pytest.mark.requirement("REQ-FUN-1", "a launch from standstill follows the driver's gear and reaches 20 km/h")
def test_launch_from_standstill_reaches_the_target_speed(bench):
    run = bench.start("launch_from_standstill")
    summary = run.wait_done()
    tcu = run.view.table("HCU_TcuCommand", 0.5, 18.0)
    selected = value_at(run.view, "GearSelect", tcu["t"] - 0.03)
    lagging = tcu["GearRequest"] != selected
    assert lagging.mean() < 0.01, f"REQ-FUN-1: GearRequest differs from the driver's GearSelect in {lagging.sum()} frames"
    t, v = run.view.series("VehicleSpeed", 6.0, 12.0)
    reached = first_time(t, v >= 18.0)
    run.expect(reached is not None and reached <= 10.5,
               f"REQ-FUN-1: the car reached {v.max():.1f} km/h by 12 s (target 20 km/h at 9 s)", seen_by=10.5)
    assert summary["engine_stalls"] == 0, f"REQ-FUN-1: the engine stalled {summary['engine_stalls']} times"


@pytest.mark.requirement("REQ-FUN-2", "stop-start: the engine stops at standstill and restarts when a gear is selected")
def test_the_engine_stops_at_standstill_and_restarts_for_the_launch(bench, requirements):
    run = bench.start("stop_start")
    summary = run.wait_done()
    ems = run.view.table("EMS_Status", 0.0, 20.0)
    stopped = ems["EngineState"] == EngineState.STOPPED
    t_stop = first_time(ems["t"], stopped)
    assert t_stop is not None and t_stop < 11.0, "REQ-FUN-2: the engine did not stop during the 12 s at standstill"
    gear = run.view.table("GSL_Status", 0.0, 20.0)
    t_select = first_time(gear["t"], gear["GearSelect"] == 1)
    t_running = first_time(ems["t"], ems["EngineState"] == EngineState.RUNNING, after=t_stop)
    limit = requirements["stop_start"]["restart_s"]
    assert t_running is not None and t_running - t_select <= limit, (
        f"REQ-FUN-2: the engine ran again {('%.2f s' % (t_running - t_select)) if t_running else 'never'} "
        f"after 1st was selected (required within {limit:g} s)")
    mcu = run.view.table("HCU_McuCommand", t_select, t_running)
    assert (mcu["IsgMode"] == IsgMode.CRANK).any(), "REQ-FUN-2: the ISG was never asked to crank the engine"
    assert run.view.series("VehicleSpeed", 17.0, 20.0)[1].min() > 10.0, "REQ-FUN-2: the car did not launch"
    assert summary["engine_stalls"] == 0


@pytest.mark.requirement("REQ-FUN-3", "with the contactor open: no ISG torque is requested and the engine is not stopped")
def test_with_the_contactor_open_the_isg_rests_and_the_engine_keeps_running(bench, requirements):
    run = bench.start("contactor_open")
    run.wait_done()
    bms = run.view.table("BMS_Status", 0.0, 25.0)
    t_open = first_time(bms["t"], bms["ContactorClosed"] == 0)
    run.require(t_open is not None and t_open < 1.2, "the BMS reports its contactor open")
    settle = t_open + (requirements["reaction"]["reaction_cycles"] + 2) * run.view.contract.hcu_cycle_s
    mcu = run.view.table("HCU_McuCommand", settle, 25.0)
    bad = (mcu["IsgTorqueRequest"] != 0.0) | (mcu["IsgMode"] == IsgMode.CRANK)
    assert not bad.any(), (f"REQ-FUN-3: ISG torque {mcu['IsgTorqueRequest'][bad][0]:.1f} N m (mode "
                           f"{int(mcu['IsgMode'][bad][0])}) requested at {mcu['t'][bad][0]:.2f} s with the contactor open")
    ems_cmd = run.view.table("HCU_EmsCommand", settle, 25.0)
    assert not (ems_cmd["EngineMode"] == EngineMode.STOP).any(), (
        "REQ-FUN-3: the HCU stopped the engine although the ISG could not restart it")
    ems = run.view.table("EMS_Status", settle, 25.0)
    assert (ems["EngineState"] != EngineState.STOPPED).all(), "REQ-FUN-3: the engine stopped"
    t, v = run.view.series("VehicleSpeed", 9.0, 14.0)
    assert v.max() > 15.0, "REQ-FUN-3: the car did not drive on the engine alone"
