"""The compiled closed loop (`isg_hil.kernel`) against the Python classes it twins: the same run,
cycle by cycle, for every driver, law, regeneration mode and variant."""

import numpy as np
import pytest

from isg_hil import config, kernel, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.kernel.layout import unsupported

pytestmark = pytest.mark.skipif(not kernel.available(), reason="numba is not installed (or ISG_HIL_FAST=0)")

LOGS = ("v", "alpha", "beta", "soc", "engine_on", "fuel_g", "distance_m_log")


def assert_same_run(compiled, python):
    for name in LOGS:
        np.testing.assert_allclose(getattr(compiled, name), getattr(python, name), rtol=1e-9, atol=1e-9, err_msg=name)
    a, b = np.array(compiled.timeseries, dtype=float), np.array(python.timeseries, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    assert compiled.energy_J == pytest.approx(python.energy_J, rel=1e-9, abs=1e-6)
    assert compiled.fuel_kg == pytest.approx(python.fuel_kg, rel=1e-9)
    assert compiled.distance_m == pytest.approx(python.distance_m, rel=1e-9)
    assert (compiled.stalls, compiled.regen_effective) == (python.stalls, python.regen_effective)


def both_loops(overrides=None, t_from=0.0, t_to=200.0, **options):
    cal = config.with_overrides(config.load_calibration(), overrides or {})
    cycle = load_cycle("nedc", 0.01, 1, t_from, t_to)
    compiled = sim.run(cycle, cal, sim.RunOptions(**options))
    python = sim.run(cycle, cal, sim.RunOptions(compiled_loop=False, **options))
    return compiled, python


@pytest.mark.parametrize("driver", ["lookahead", "pi"])
@pytest.mark.parametrize("regen", ["off", "reg1", "reg2", "reg3"])
def test_every_driver_and_regeneration_mode_gives_the_same_run(driver, regen):
    compiled, python = both_loops(driver=driver, regen=regen)
    assert_same_run(compiled, python)
    assert python.energy_J["regen"] > 0 or regen == "off"        # the segment exercises what it compares


@pytest.mark.parametrize("variant", ["base16", "base13", "stopstart"])
def test_every_variant_gives_the_same_run(variant):
    assert_same_run(*both_loops(variant=variant))


@pytest.mark.parametrize("law", ["error", "pid", "2dof"])
def test_every_control_law_gives_the_same_run(law):
    assert_same_run(*both_loops({"driver.lookahead.law": law}))


@pytest.mark.parametrize("case", [
    {"overrides": {"driver.common.knows_pedal_map": False}},        # eq. 44 linear instead of the learned map
    {"soc_initial": 0.42},                                           # below SoC_lm: Upsilon > 1 (eq. 11), eq. 12
    {"soc_initial": 0.74},                                           # above SoC_hm: Upsilon < 1, the DoD limit acts
    {"overrides": {"driver.common.reaction_delay_s": 0.0, "driver.common.pedal_lag_s": 0.0}},
    {"t_from": 780.0, "t_to": 1180.0},                               # the EUDC: fifth gear, 120 km/h
    {"dt": 0.01},                                                    # one plant step per controller cycle
])
def test_calibrations_soc_and_segments_give_the_same_run(case):
    case = dict(case)
    assert_same_run(*both_loops(case.pop("overrides", None), **case))


def test_the_compiled_loop_is_the_default_and_runs_the_whole_cycle_alike():
    cal = config.load_calibration()
    cycle = load_cycle("nedc", 0.01, 1, None, None)
    compiled = sim.run(cycle, cal, sim.RunOptions())
    python = sim.run(cycle, cal, sim.RunOptions(compiled_loop=False))
    assert_same_run(compiled, python)
    assert figures(compiled, cal) == pytest.approx(figures(python, cal), rel=1e-9)


def figures(result, cal) -> dict:
    """The summary's numbers, flat, without the wall-clock ones."""
    summary = metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 1)
    flat = {}
    for key, value in summary.items():
        for name, x in (value.items() if isinstance(value, dict) else [(None, value)]):
            if isinstance(x, (int, float)) and key not in ("wall_s", "realtime_factor"):
                flat[(key, name)] = x
    return flat


def test_a_calibration_beyond_the_records_takes_the_python_loop():
    assert unsupported(config.load_calibration(), sim.RunOptions()) is None
    # a 1 ms controller cycle with t_ad = 2 s needs a history of 2001 cycles
    cal = config.with_overrides(config.load_calibration(), {"driver.lookahead.lookahead_time_s": 2.0})
    assert "look-ahead time" in unsupported(cal, sim.RunOptions(cycle_s=0.001))
    assert not kernel.usable(cal, sim.RunOptions(cycle_s=0.001))


def test_a_non_finite_state_stops_the_compiled_loop_with_one_line():
    """The compiled loop divides without raising (numpy's error model); the runner checks each chunk."""
    from isg_hil.kernel import check_finite, records_of

    _, states, _ = records_of(config.load_calibration(), sim.RunOptions())
    check_finite(states[0], 0.01)                      # the initial state is finite
    states[0]["v"], states[0]["cycles_done"] = float("nan"), 1234
    with pytest.raises(sim.SimulationError, match=r"non-finite state by t = 12.34 s"):
        check_finite(states[0], 0.01)
