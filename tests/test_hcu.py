"""The HCU strategy's functions (eq. 9-12, REG1-3) and its reactions to a VehicleStatus."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from isg_hil import sim
from isg_hil.hcu.regen import regen_torque
from isg_hil.hcu.torque_split import isg_capability, soc_factor, split
from isg_hil.options import RunOptions
from isg_hil.signals import ClutchState, EngineMode, EngineState, IsgMode, VehicleStatus
from isg_hil.units import RPM


def params(cal, regen="reg3", variant="torquesplit"):
    return sim.Records.of(cal, RunOptions(regen=regen, variant=variant)).params[0]


def test_soc_factor_eq_11(cal):
    p, c = params(cal), cal.hcu.soc
    assert soc_factor(p, 0.57, 100.0, 80.0) == 1.0
    assert soc_factor(p, c.high + 0.01, 100.0, 80.0) == pytest.approx(2.718281828 ** (-c.k_high * 0.01))
    assert soc_factor(p, c.low - 1.0, 100.0, 80.0) == pytest.approx(100.0 / 80.0, rel=1e-6)   # towards full load


def test_isg_capability_eq_12(cal):
    p, c = params(cal), cal.hcu.soc
    assert isg_capability(p, 0.9, 50.0) == 50.0
    assert isg_capability(p, 0.5 * (c.hard_low + c.hard_high), 50.0) == pytest.approx(25.0)
    assert isg_capability(p, c.hard_low - 0.01, 50.0) == 0.0


@given(demand=st.floats(0, 200), eline=st.floats(0, 100), cap=st.floats(0, 60), gen=st.floats(0, 60))
def test_split_delivers_the_demand_whenever_it_can(demand, eline, cap, gen):
    t_ice, t_isg = split(demand, eline, 110.0, cap, gen)
    assert -gen - 1e-9 <= t_isg <= cap + 1e-9
    assert t_ice <= 110.0 + 1e-9
    if demand <= 110.0 + cap:
        assert t_ice + t_isg == pytest.approx(demand, abs=1e-6)


def test_reg3_never_reads_the_brake_pedal_travel(cal):
    p = params(cal, "reg3")
    for omega in (120.0, 200.0, 300.0):
        torques = {regen_torque(p, omega, 20.0, True, beta, 60.0, 0.6) for beta in (0.012, 0.1, 0.5, 1.0)}
        assert len(torques) == 1 and torques.pop() < 0.0
        assert regen_torque(p, omega, 20.0, False, 0.0, 60.0, 0.6) > regen_torque(p, omega, 20.0, True, 0.1, 60.0, 0.6)


def test_reg1_grows_with_travel_and_is_capacity_limited(cal):
    p = params(cal, "reg1")
    small = regen_torque(p, 200.0, 24.5, True, 0.02, 40.0, 0.6)
    large = regen_torque(p, 200.0, 24.5, True, 0.5, 40.0, 0.6)
    assert small > large == -40.0


def test_dod_limit_applies_to_reg2_and_reg3_only(cal):
    top = cal.hcu.soc.low + cal.hcu.soc.dod_limit
    for mode, limited in (("reg1", False), ("reg2", True), ("reg3", True)):
        t = regen_torque(params(cal, mode), 200.0, 24.5, True, 0.1, 40.0, top + 0.001)
        assert (t == 0.0) == limited


def test_regen_fades_out_at_low_engine_speed(cal):
    assert regen_torque(params(cal, "reg3"), 1000 * RPM, 20.0, True, 0.1, 60.0, 0.6) == 0.0


def driving_status(**kw):
    s = VehicleStatus(accel_pedal=0.3, vehicle_speed=10.0, gear_select=2, engine_speed=245.0,
                      engine_torque_max=110.0, engine_torque_min=-16.0, engine_state=EngineState.RUNNING,
                      isg_motor_limit=40.0, isg_generator_limit=40.0, gear_actual=2,
                      clutch_state=ClutchState.LOCKED, soc=0.58, contactor_closed=True)
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def make_hcu(cal, variant="torquesplit", regen="reg3"):
    return sim.Hcu(cal, RunOptions(variant=variant, regen=regen))


def test_hcu_releases_to_fuel_cut_and_regen(cal):
    cmd = make_hcu(cal).step(driving_status(accel_pedal=0.0))
    assert cmd.engine_mode == EngineMode.FUEL_CUT
    assert cmd.isg_mode == IsgMode.REGEN and cmd.isg_torque_request < 0.0


def test_base_variant_never_uses_the_isg(cal):
    for status in (driving_status(), driving_status(accel_pedal=0.0, brake_switch=True, brake_pedal=0.2)):
        cmd = make_hcu(cal, "base13").step(status)
        assert cmd.isg_mode == IsgMode.OFF and cmd.isg_torque_request == 0.0


def test_stop_start_stops_in_neutral_and_restarts_with_the_isg(cal):
    hcu = make_hcu(cal, "stopstart")
    idle = driving_status(accel_pedal=0.0, vehicle_speed=0.0, gear_select=0, gear_actual=0, engine_speed=81.7)
    cmds = [hcu.step(idle) for _ in range(300)]
    assert cmds[-1].engine_mode == EngineMode.STOP
    stopped = driving_status(accel_pedal=0.0, vehicle_speed=0.0, gear_select=1, clutch_open_request=True,
                             engine_speed=0.0, engine_state=EngineState.STOPPED)
    cmd = hcu.step(stopped)
    assert cmd.engine_start_request and cmd.isg_mode == IsgMode.CRANK
