"""Hand-checkable physics of the pure plant (eq. 1-8), on the records the closed loop uses."""

import pytest

from isg_hil import loop, records, sim
from isg_hil.options import RunOptions
from isg_hil.plant import engine
from isg_hil.units import RPM


@pytest.fixture
def run(cal):
    return sim.Records.of(cal, RunOptions(dt=0.001))


def start(run, omega, v, soc=0.6, **actuators):
    """A fresh plant state at (omega, v, soc) with the actuators `act_<name>` held."""
    run.state = records.initial_state(run.params)
    s = run.state[0]
    s["omega"], s["v"], s["soc"] = omega, v, soc
    s["act_gear"], s["act_clutch_torque"] = 0, 0.0
    for name, value in actuators.items():
        s[f"act_{name}"] = value
    return s


def step(run, n):
    loop.plant_steps(run.params, run.state, n)
    return run.state[0]


def kinetic(run, s):
    return 0.5 * run.params[0]["mass_v"] * s["v"] ** 2


def test_coast_down_loses_exactly_the_road_load_work(run):
    before = kinetic(run, start(run, 0.0, 25.0))
    s = step(run, 20000)                                 # 20 s, declutched, no brake
    assert 15.0 < s["v"] < 25.0
    assert before - kinetic(run, s) == pytest.approx(s["e_air"] + s["e_roll"], rel=1e-9)


def test_braking_energy_balance(run):
    before = kinetic(run, start(run, 0.0, 20.0, brake_force=3000.0))
    s = step(run, 3000)
    assert before - kinetic(run, s) == pytest.approx(s["e_air"] + s["e_roll"] + s["e_mech_brake"], rel=1e-9)


def test_brake_holds_a_stopped_car_and_never_reverses(run):
    start(run, 0.0, 0.5, brake_force=5000.0)
    assert step(run, 2000)["v"] == 0.0


def test_locked_clutch_conserves_momentum(run):
    """No external torque or force: J_e omega + m_v v / r_v is conserved and the slip is removed."""
    p = run.params[0]
    for name in ("air_k", "roll_force", "engine_friction_c0_Nm", "engine_friction_c1_Nm_per_rad_s",
                 "engine_friction_c2_Nm_per_rad2_s2"):
        p[name] = 0.0
    r_v, J_e, m_v = p["speed_ratio"][2], p["J_e"], p["mass_v"]
    s = start(run, 100.0, 100.0 / r_v + 0.05, gear=2, clutch_torque=240.0)    # slip -1.2 rad/s, in the stick band
    before = J_e * s["omega"] + m_v * s["v"] / r_v
    s = step(run, 10)
    assert J_e * s["omega"] + m_v * s["v"] / r_v == pytest.approx(before, rel=1e-12)
    assert s["stuck"] and abs(s["omega"] - r_v * s["v"]) < 1e-9


def test_clutch_slips_above_its_capacity_and_sticks_below(run):
    r_v = run.params[0]["speed_ratio"][1]
    start(run, 150.0, 150.0 / r_v, gear=1, clutch_torque=20.0, combustion_torque=130.0)
    s = step(run, 50)
    assert not s["stuck"] and s["clutch_torque"] == pytest.approx(20.0)  # 130 N m in, 20 N m capacity: slips
    start(run, 150.0, 150.0 / r_v, gear=1, clutch_torque=240.0, combustion_torque=60.0)
    s = step(run, 50)
    assert s["stuck"] and abs(s["slip"]) < 1e-6


def test_soc_integrates_isg_power_with_sign_and_efficiency(run, cal):
    cap = cal.bms.capacity_Ah * 3600 * cal.bms.voltage_nominal_V
    friction = engine.friction(run.params[0], 200.0)
    # generating 20 N m at ~200 rad/s for 1 s with the engine holding the speed
    start(run, 200.0, 0.0, isg_torque=-20.0, combustion_torque=20.0 + friction)
    s = step(run, 1000)
    expected = 20.0 * 200.0 * cal.mcu.efficiency_charge / cap           # eq. 7, 8: charging raises SoC
    assert s["soc"] - 0.6 == pytest.approx(expected, rel=1e-3)
    start(run, 200.0, 0.0, isg_torque=20.0, combustion_torque=friction - 20.0 if friction > 20 else 0.0)
    s = step(run, 1)
    assert s["soc"] < 0.6                                               # motoring discharges
    assert (0.6 - s["soc"]) * cap == pytest.approx(20.0 * 200.0 / cal.mcu.efficiency_discharge * 0.001, rel=1e-2)


def test_engine_loss_is_friction_work(run):
    start(run, 150.0, 0.0)
    s = step(run, 100)
    assert 0.5 * run.params[0]["J_e"] * (150.0 ** 2 - s["omega"] ** 2) == pytest.approx(s["e_engine_loss"], rel=1e-9)


def test_fuel_model_and_eline(run):
    p = run.params[0]
    best = min(engine.bsfc(p, 3000 * RPM, float(t)) for t in range(40, 118))
    assert 235 < best < 265                    # a 1.3 L gasoline engine: about 246 g/kWh near 2900 rpm
    for n in (1500, 2500, 3500):
        assert engine.eline(p, n * RPM) / engine.max_torque(p, n * RPM) == pytest.approx(0.8, abs=0.03)
    assert engine.fuel_rate(p, 200.0, -engine.friction(p, 200.0)) == 0.0   # fuel cut burns nothing
