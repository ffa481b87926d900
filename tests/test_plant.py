"""Hand-checkable physics of the pure plant (eq. 1-8)."""

import numpy as np
import pytest

from isg_hil.plant import Actuators, Battery, EngineModel, IsgModel, Plant, PlantState, VehicleModel


@pytest.fixture
def plant(cal):
    engine = EngineModel(cal.ems.engine_1300, cal.ems)
    isg = IsgModel(cal.mcu)
    vehicle = VehicleModel(cal.vehicle, cal.tcu, engine.inertia, isg.inertia)
    return Plant(engine, isg, vehicle, Battery(cal.bms, cal.mcu), cal.tcu.clutch.static_friction_factor,
                 cal.tcu.clutch.stick_band_rad_s, 0.001)


def kinetic(plant, s):
    return 0.5 * plant.vehicle.mass_v * s.v ** 2


def test_coast_down_loses_exactly_the_road_load_work(plant):
    s = PlantState(omega=0.0, v=25.0, soc=0.6)
    before = kinetic(plant, s)
    plant.advance(s, Actuators(gear=0), 20000)                 # 20 s, declutched, no brake
    lost = before - kinetic(plant, s)
    work = s.energy["air"] + s.energy["roll"]
    assert 15.0 < s.v < 25.0
    assert lost == pytest.approx(work, rel=1e-9)


def test_braking_energy_balance(plant):
    s = PlantState(omega=0.0, v=20.0, soc=0.6)
    before = kinetic(plant, s)
    plant.advance(s, Actuators(gear=0, brake_force=3000.0), 3000)
    assert before - kinetic(plant, s) == pytest.approx(s.energy["air"] + s.energy["roll"] + s.energy["mech_brake"], rel=1e-9)


def test_brake_holds_a_stopped_car_and_never_reverses(plant):
    s = PlantState(omega=0.0, v=0.5, soc=0.6)
    plant.advance(s, Actuators(gear=0, brake_force=5000.0), 2000)
    assert s.v == 0.0


def test_locked_clutch_conserves_momentum(plant):
    """No external torque or force: J_e omega + m_v v / r_v is conserved and the slip is removed."""
    veh = plant.vehicle
    r_v = veh.speed_ratio(2)
    s = PlantState(omega=100.0, v=100.0 / r_v + 0.05, soc=0.6)     # slip -1.2 rad/s, inside the stick band
    air_k, roll = veh.air_k, veh.roll_force
    veh.air_k, veh.roll_force = 0.0, 0.0
    c0 = plant.engine.c0, plant.engine.c1, plant.engine.c2
    plant.engine.c0 = plant.engine.c1 = plant.engine.c2 = 0.0
    try:
        before = veh.engine_inertia * s.omega + veh.mass_v * s.v / r_v
        plant.advance(s, Actuators(gear=2, clutch_torque=240.0), 10)
        after = veh.engine_inertia * s.omega + veh.mass_v * s.v / r_v
    finally:
        veh.air_k, veh.roll_force = air_k, roll
        plant.engine.c0, plant.engine.c1, plant.engine.c2 = c0
    assert after == pytest.approx(before, rel=1e-12)
    assert s.stuck and abs(s.omega - r_v * s.v) < 1e-9


def test_clutch_slips_above_its_capacity_and_sticks_below(plant):
    r_v = plant.vehicle.speed_ratio(1)
    s = PlantState(omega=150.0, v=150.0 / r_v, soc=0.6)
    plant.advance(s, Actuators(gear=1, clutch_torque=20.0, combustion_torque=130.0), 50)
    assert not s.stuck and s.clutch_torque == pytest.approx(20.0)  # 130 N m in, 20 N m capacity: slips
    s = PlantState(omega=150.0, v=150.0 / r_v, soc=0.6)
    plant.advance(s, Actuators(gear=1, clutch_torque=240.0, combustion_torque=60.0), 50)
    assert s.stuck and abs(s.slip) < 1e-6


def test_soc_integrates_isg_power_with_sign_and_efficiency(plant, cal):
    cap = cal.bms.capacity_Ah * 3600 * cal.bms.voltage_nominal_V
    s = PlantState(omega=200.0, v=0.0, soc=0.6)
    # generating 20 N m at ~200 rad/s for 1 s with the engine holding the speed
    friction = plant.engine.friction(200.0)
    plant.advance(s, Actuators(gear=0, isg_torque=-20.0, combustion_torque=20.0 + friction), 1000)
    expected = 20.0 * 200.0 * cal.mcu.efficiency_charge / cap           # eq. 7, 8: charging raises SoC
    assert s.soc - 0.6 == pytest.approx(expected, rel=1e-3)
    s = PlantState(omega=200.0, v=0.0, soc=0.6)
    plant.advance(s, Actuators(gear=0, isg_torque=20.0, combustion_torque=friction - 20.0 if friction > 20 else 0.0), 1)
    assert s.soc < 0.6                                                  # motoring discharges
    assert (0.6 - s.soc) * cap == pytest.approx(20.0 * 200.0 / cal.mcu.efficiency_discharge * 0.001, rel=1e-2)


def test_engine_loss_is_friction_work(plant):
    s = PlantState(omega=150.0, v=0.0, soc=0.6)
    plant.advance(s, Actuators(gear=0), 100)
    j_e = plant.vehicle.engine_inertia
    assert 0.5 * j_e * (150.0 ** 2 - s.omega ** 2) == pytest.approx(s.energy["engine_loss"], rel=1e-9)


def test_fuel_model_and_eline(cal):
    engine = EngineModel(cal.ems.engine_1300, cal.ems)
    rpm = 3.14159265 / 30
    best = min(engine.bsfc(3000 * rpm, t) for t in range(40, 118))
    assert 235 < best < 265                                   # DESIGN.md: ~246 g/kWh near 2900 rpm
    for n in (1500, 2500, 3500):
        assert engine.eline(n * rpm) / engine.max_torque(n * rpm) == pytest.approx(0.8, abs=0.03)
    assert engine.fuel_rate(200.0, engine.min_torque(200.0)) == 0.0   # fuel cut burns nothing


def test_the_compiled_and_the_plain_python_integrator_give_the_same_run():
    """The numba integrator is the same function compiled: every logged value of the Python loop agrees."""
    from isg_hil import config, sim
    from isg_hil.cycles import load_cycle
    from isg_hil.plant.powertrain import compiled_kernel, integrate

    cal = config.load_calibration()
    cycle = load_cycle("nedc", 0.01, 1, 0.0, 200.0)
    fast = sim.run(cycle, cal, sim.RunOptions(compiled_loop=False))
    plain = sim.run(cycle, cal, sim.RunOptions(compiled_loop=False, compiled_plant=False))
    if compiled_kernel()[0] is integrate:
        pytest.skip("numba is not installed (or ISG_HIL_FAST=0): only the plain path exists here")
    a, b = np.array(fast.timeseries, dtype=float), np.array(plain.timeseries, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    assert fast.energy_J == pytest.approx(plain.energy_J, rel=1e-9)
