"""The DP fuel bound (`isg-hil optimal`): below the rule-based HCU, the same model as the forward plant."""

import subprocess
import sys

import numpy as np
import pytest

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.optimal import dp
from isg_hil.options import RunOptions
from isg_hil.studies.optimal import OptimalError, fuel_bound


def _forward(variant, t_to=None):
    cal = config.load_calibration()
    result = sim.run(load_cycle("nedc", 0.01, 1, None, t_to), cal, RunOptions(variant=variant))
    return metrics.summarise(result, cal.vehicle.mass_kg, cal.ems.fuel_density_kg_per_L, "nedc", 1)


def test_bound_is_below_the_rule_based_hcu_on_nedc_0_200_ending_as_charged():
    rule = _forward("torquesplit", t_to=200)
    bound = fuel_bound("nedc", t_to=200, soc_step=0.001, controls=20, terminal_soc=rule["soc"]["end"])
    assert bound.soc[-1] >= rule["soc"]["end"] - 0.0005
    assert bound.fuel_total_g < rule["fuel"]["grams"]


def test_quasi_static_model_with_the_isg_idle_is_the_forward_stop_start_car():
    """With zero ISG torque the DP's stage cost summed over the NEDC is the forward plant's
    stop-start variant (no torque split, no regeneration): the same fuel functions, within 1 %."""
    cal = config.load_calibration()
    rec = sim.Records.of(cal, RunOptions(variant="torquesplit"))
    p = rec.params[0]
    speed, gear, clutch_open, gear_change = sim.cycle_arrays(load_cycle("nedc", 0.01))
    n = (len(speed) - 1) // 100
    omega, demand, mode = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    dp.step_demands(p, speed, gear, clutch_open, gear_change, 100, omega, demand, mode)
    grams = 1000.0 * sum(dp.stage(p, omega[j], demand[j], mode[j], 0.0)[0] for j in range(n))
    forward = _forward("stopstart")
    assert abs(forward["soc"]["end"] - forward["soc"]["start"]) < 0.002      # the ISG only cranked
    assert grams == pytest.approx(forward["fuel"]["grams"], rel=0.01)


def test_optimal_trajectory_keeps_every_limit():
    cal = config.load_calibration()
    bound = fuel_bound("nedc", t_to=300, soc_step=0.001, controls=20)
    assert bound.soc[-1] >= bound.soc_initial - 0.0005
    assert (bound.soc > cal.bms.soc_hard_min).all() and (bound.soc < cal.bms.soc_hard_max).all()
    assert np.abs(bound.isg_Nm).max() <= cal.mcu.torque_base_Nm + 1e-9
    power = np.abs(bound.isg_Nm * bound.omega)
    assert power.max() <= cal.mcu.power_max_W * (1 + 1e-9)
    assert (bound.isg_Nm[bound.mode == dp.OFF] == 0.0).all()                 # engine and ISG off at rest


def test_bad_bound_options_are_one_line_errors():
    with pytest.raises(OptimalError, match="--step"):
        fuel_bound("nedc", step_s=0.015)
    with pytest.raises(OptimalError, match="terminal SoC"):
        fuel_bound("nedc", t_to=20, terminal_soc=0.95)
    with pytest.raises(OptimalError, match="--soc 0.95"):
        fuel_bound("nedc", t_to=20, soc_initial=0.95)
    with pytest.raises(OptimalError, match="shorter than one DP step"):
        fuel_bound("nedc", t_to=0.5)
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", "optimal", "--variant", "base16", "--out", "/tmp/x"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "torque-split hybrid" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.slow
def test_optimal_command_writes_the_bound_beside_the_rule_based_run(tmp_path):
    done = subprocess.run([sys.executable, "-m", "isg_hil.cli", "optimal", "--to", "120", "--soc-step", "0.002",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "least fuel" in done.stdout and "rule-based HCU on the same cycle" in done.stdout
    header = (tmp_path / "optimal.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,v_kmh,mode,engine_speed_rpm,crank_demand_Nm,isg_torque_Nm")
    assert (tmp_path / "optimal.png").stat().st_size > 10_000
    assert (tmp_path / "rule_based" / "summary.json").exists()


def test_the_optimum_replayed_in_the_closed_loop_comes_within_2_percent_on_the_eudc():
    from isg_hil.studies.optimal import replay

    again = replay(fuel_bound("eudc", soc_step=0.001))
    assert abs(again.gap_pct) <= 2.0          # against the DP re-solved to the replay's own end SoC
