import pytest

from isg_hil import sim
from isg_hil.hcu.pedal import PedalInterpreter


@pytest.fixture
def knowledge(cal):
    return sim.build_car(cal, sim.RunOptions()).knowledge


def test_pedal_map_inversion_round_trips(cal, knowledge):
    pedal = PedalInterpreter(cal.hcu.pedal)
    for omega in (90.0, 200.0, 350.0, 600.0):
        for alpha in (0.08, 0.2, 0.45, 0.8):
            assert knowledge.pedal_travel(pedal.phi(alpha, omega), omega) == pytest.approx(alpha, abs=1e-9)


def test_thresholds_are_ordered_eq_46_to_48(knowledge):
    for v_d, gear in ((4.0, 1), (8.9, 2), (13.9, 3), (27.8, 5)):
        v_pass, v1_reg, v_reg = knowledge.thresholds(v_d, gear)
        assert v_reg < v1_reg < v_pass < 0.0


def test_declutched_thresholds_are_road_load_only(knowledge):
    v_pass, v1_reg, v_reg = knowledge.thresholds(10.0, 0)
    assert v_pass == v1_reg == v_reg == pytest.approx(-knowledge.vehicle.road_load(10.0) / knowledge.m_star[0])


def test_total_equivalent_mass_eq_15(knowledge, cal):
    r_v = cal.tcu.gear_ratios[0] * cal.tcu.final_drive_ratio / cal.vehicle.wheel_radius_m
    expected = cal.vehicle.mass_kg + 0.15 * r_v ** 2 + cal.vehicle.wheel_inertia_kgm2 / cal.vehicle.wheel_radius_m ** 2
    assert knowledge.m_star[1] == pytest.approx(expected)


@pytest.mark.parametrize("law", ["speed", "error", "pid", "2dof"])
def test_every_u_law_drives_the_first_ece_hill(cal, law):
    import dataclasses

    from isg_hil import metrics
    from isg_hil.cycles import load_cycle

    driver = dataclasses.replace(cal.driver, lookahead=dataclasses.replace(cal.driver.lookahead, law=law))
    cal = dataclasses.replace(cal, driver=driver)
    cycle = load_cycle("nedc", 0.01, 1, 0, 50)
    result = sim.run(cycle, cal, sim.RunOptions())
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 1)
    # the D-term on the actual acceleration (error, pid) slows the response (eq. 40): they fall behind
    tolerance = 0.05 if law in ("speed", "2dof") else 0.15
    assert s["distance_km"] * 1000 == pytest.approx(cycle.distance_m, rel=tolerance)   # ECE-15's first hill
    assert s["speed_error_kmh"]["max_abs"] < 6.0
