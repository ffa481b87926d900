"""The ECMS HCU (`hcu.strategy = "ecms"`): its split, its SoC balance, and the DP bound below it."""

import pytest

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.hcu.ecms import ecms_split, equivalence
from isg_hil.options import RunOptions
from isg_hil.studies.optimal import fuel_bound
from isg_hil.units import RPM


def _params(**ecms):
    cal = config.with_overrides(config.load_calibration(), {"hcu.strategy": "ecms",
                                                            **{f"hcu.ecms.{k}": v for k, v in ecms.items()}}, "test")
    return sim.Records.of(cal, RunOptions()).params[0]


def test_split_meets_the_demand_within_the_engine_and_isg_limits():
    p = _params()
    for rpm, demand in [(1500, 20.0), (2500, 60.0), (3000, 110.0), (2000, 150.0)]:
        omega = rpm * RPM
        engine_max = 100.0
        t_ice, t_isg = ecms_split(p, demand, omega, 0.6, engine_max, 80.0, 60.0)
        assert 0.0 <= t_ice <= engine_max and -60.0 <= t_isg <= 80.0
        if demand <= engine_max + 80.0:
            assert t_ice + t_isg == pytest.approx(demand, abs=1e-9)


def test_expensive_battery_energy_is_not_spent_and_free_energy_is():
    omega = 2000 * RPM
    assert ecms_split(_params(equivalence_factor=10.0, soc_gain=0.0), 50.0, omega, 0.6, 100.0, 80.0, 60.0)[1] <= 0.0
    # s = 0: the battery costs nothing, so the ISG motors to its capability
    free = _params(equivalence_factor=0.5, soc_gain=1000.0, soc_target=0.1)
    assert equivalence(free, 0.6) == 0.0
    assert ecms_split(free, 50.0, omega, 0.6, 100.0, 40.0, 60.0)[1] == pytest.approx(40.0)


def test_soc_feedback_raises_the_price_of_battery_energy_below_the_target():
    p = _params()
    assert equivalence(p, 0.55) > equivalence(p, 0.60) > equivalence(p, 0.65)


@pytest.mark.slow
def test_ecms_is_soc_balanced_over_five_nedcs():
    cal = config.with_overrides(config.load_calibration(), {"hcu.strategy": "ecms"}, "test")
    result = sim.run(load_cycle("nedc", 0.01, 5), cal, RunOptions())
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 5)
    assert abs(s["soc"]["last_cycle_delta"]) <= 0.01
    assert cal.bms.soc_hard_min < s["soc"]["min"] and s["soc"]["max"] < cal.bms.soc_hard_max
    assert s["engine_stalls"] == 0


def test_bound_is_below_ecms_on_nedc_0_200_ending_as_charged():
    cal = config.with_overrides(config.load_calibration(), {"hcu.strategy": "ecms"}, "test")
    result = sim.run(load_cycle("nedc", 0.01, 1, None, 200), cal, RunOptions())
    s = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 1)
    bound = fuel_bound("nedc", t_to=200, soc_step=0.001, controls=20, terminal_soc=s["soc"]["end"])
    assert bound.fuel_total_g < s["fuel"]["grams"]


def test_our_hcu_takes_the_time_scale_the_harness_sets(monkeypatch):
    from isg_hil.cli.hcu import hcu_time_scale
    from isg_hil.shell.common import ShellError

    monkeypatch.delenv("ISG_HIL_TIME_SCALE", raising=False)
    assert hcu_time_scale(None) == 1.0
    monkeypatch.setenv("ISG_HIL_TIME_SCALE", "5.0")
    assert hcu_time_scale(None) == 5.0 and hcu_time_scale(2.0) == 2.0
    monkeypatch.setenv("ISG_HIL_TIME_SCALE", "fast")
    with pytest.raises(ShellError, match="ISG_HIL_TIME_SCALE"):
        hcu_time_scale(None)


def test_a_sweep_runs_either_strategy():
    from isg_hil.sweeps import sweep

    rows = sweep({"hcu.strategy": ["rule", "ecms"]}, cycle="nedc", t_to=120)
    assert [r["hcu.strategy"] for r in rows] == ["rule", "ecms"]
    assert rows[0]["fuel_l_per_100km"] != rows[1]["fuel_l_per_100km"]
