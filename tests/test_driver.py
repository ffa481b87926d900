import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.driver.knowledge import known_pedal_travel, thresholds
from isg_hil.driver.rule_based import lookahead_target
from isg_hil.hcu.pedal import pedal_map
from isg_hil.options import RunOptions
from isg_hil.plant.vehicle import road_load


@pytest.fixture
def records(cal):
    return sim.Records.of(cal, RunOptions())


@pytest.fixture
def p(records):
    return records.params[0]


@pytest.fixture
def s(records):
    return records.state[0]


def test_pedal_map_inversion_round_trips(p, s):
    assert p["driver_common_knows_pedal_map"]
    for omega in (90.0, 200.0, 350.0, 600.0):
        for alpha in (0.08, 0.2, 0.45, 0.8):
            assert known_pedal_travel(p, s, pedal_map(p, alpha, omega), omega) == pytest.approx(alpha, abs=1e-9)


def test_thresholds_are_ordered_eq_46_to_48(p, s):
    for v_d, gear in ((4.0, 1), (8.9, 2), (13.9, 3), (27.8, 5)):
        v_pass, v1_reg, v_reg = thresholds(p, s, v_d, gear)
        assert v_reg < v1_reg < v_pass < 0.0


def test_declutched_thresholds_are_road_load_only(p, s):
    v_pass, v1_reg, v_reg = thresholds(p, s, 10.0, 0)
    assert v_pass == v1_reg == v_reg == pytest.approx(-road_load(p, 10.0) / p["m_star"][0])


def test_total_equivalent_mass_eq_15(p, cal):
    r_v = cal.tcu.gear_ratios[0] * cal.tcu.final_drive_ratio / cal.vehicle.wheel_radius_m
    expected = cal.vehicle.mass_kg + 0.15 * r_v ** 2 + cal.vehicle.wheel_inertia_kgm2 / cal.vehicle.wheel_radius_m ** 2
    assert p["m_star"][1] == pytest.approx(expected)


@pytest.mark.parametrize("law", ["speed", "error", "pid", "2dof"])
def test_every_u_law_drives_the_first_ece_hill(cal, law):
    driver = dataclasses.replace(cal.driver, lookahead=dataclasses.replace(cal.driver.lookahead, law=law))
    cal = dataclasses.replace(cal, driver=driver)
    cycle = load_cycle("nedc", 0.01, 1, 0, 50)
    result = sim.run(cycle, cal, RunOptions())
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 1)
    # the D-term on the actual acceleration (error, pid) slows the response (eq. 40): they fall behind
    tolerance = 0.05 if law in ("speed", "2dof") else 0.15
    assert s["distance_km"] * 1000 == pytest.approx(cycle.distance_m, rel=tolerance)   # ECE-15's first hill
    assert s["speed_error_kmh"]["max_abs"] < 6.0


def _target_params(cal, steps, decay=1.0):
    cal = config.with_overrides(cal, {"driver.lookahead.steps": steps, "driver.lookahead.step_decay": decay}, "test")
    return sim.Records.of(cal, RunOptions()).params[0]


def test_one_step_lookahead_point_is_the_papers_v_d_t_plus_t_ad(cal):
    p = _target_params(cal, 1)
    speed = np.linspace(0.0, 20.0, 1001)
    n_ad = int(p["n_ad"])
    assert lookahead_target(p, speed, 10) == speed[10 + n_ad]
    assert lookahead_target(p, speed, 990) == speed[-1]                      # held at the cycle's end


def test_multi_step_lookahead_point_is_the_weighted_mean_of_the_secants(cal):
    p = _target_params(cal, 3, 0.5)
    n_ad = int(p["n_ad"])
    speed = np.zeros(2000)
    speed[n_ad], speed[2 * n_ad], speed[3 * n_ad] = 3.0, -2.0, 6.0
    weights = np.array([1.0, 0.5, 0.25]) / 1.75
    v_ad_t_ad = weights @ np.array([3.0 / 1, -2.0 / 2, 6.0 / 3])           # sum w_i (v_i - v_d) / i
    assert lookahead_target(p, speed, 0) == pytest.approx(v_ad_t_ad, rel=1e-12)


def test_lookahead_steps_must_be_a_whole_number(cal):
    with pytest.raises(config.ConfigError, match="whole number"):
        config.with_overrides(cal, {"driver.lookahead.steps": 2.5}, "test")


@pytest.mark.slow
def test_one_step_reproduces_the_nedc_figures_from_before_the_multi_step_driver():
    from isg_hil.sweeps import sweep

    golden = json.loads((Path(__file__).parent / "data" / "nedc_one_step_lookahead.json").read_text())["rows"]
    rows = sweep({"regen": ["reg3", "off"], "driver": ["lookahead"], "driver.lookahead.steps": [1]}, cycle="nedc")
    for want, got in zip(golden, rows):
        assert {k: got[k] for k in want} == want                  # bit for bit, not approximately


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wltc3b", "udds", "hwfet", "us06"])
def test_lookahead_driver_drives_the_new_cycles_within_their_band(cal, name):
    from isg_hil.studies.lookahead import target_switches

    cycle = load_cycle(name, 0.01)
    result = sim.run(cycle, cal, RunOptions())
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, name, 1)
    assert s["distance_km"] * 1000 == pytest.approx(cycle.distance_m, rel=0.005)
    assert s["speed_error_kmh"]["outside_tolerance_s"] <= 0.02 * cycle.duration_s
    assert s["engine_stalls"] == 0
    # not the 5 per minute (docs/results.md: the cycles themselves ask for more); no more than 1.5 x
    # the switches of a driver who follows the target exactly
    assert s["pedal"]["switches_per_min"] <= 1.5 * target_switches(name)
