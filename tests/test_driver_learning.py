"""The driver learning the HCU it drives (driver/learning.py, --hcu-knowledge learn), offline."""

import subprocess
import sys

import numpy as np
import pytest

from isg_hil import config, records, sim
from isg_hil.cycles import load_cycle
from isg_hil.driver.learning import learn_hcu, learn_regen, learned_share, monotone
from isg_hil.hcu.pedal import pedal_map
from isg_hil.hcu.regen import phase_torque
from isg_hil.maps import curve
from isg_hil.options import RunOptions
from isg_hil.run_inputs import hcu_knowledge, seed_learning, write_learned_hcu
from isg_hil.sim import SimulationError
from isg_hil.units import RPM

CAL = hcu_knowledge(config.load_calibration(), "learn", offline=True)


@pytest.fixture(scope="module")
def nedc():
    """One NEDC against our HCU, the driver starting from the linear pedal and no regeneration."""
    result = sim.run(load_cycle("nedc", 0.01), CAL, RunOptions())
    return result, sim.Records.of(CAL, RunOptions()).params[0]


def test_the_learned_pedal_map_is_our_hcus_where_the_nedc_drives(nedc):
    """Evaluated at every pressed-pedal point of the run (20 Hz), the learned Phi_hat against our
    HCU's Phi (figure 5a): within 0.5 % of the maximum torque RMS and 1 % at the 95th percentile."""
    result, p = nedc
    rows = np.array(result.timeseries)
    alpha, rpm = rows[:, 3], rows[:, 7]
    pressed = alpha > CAL.driver.common.alpha_zero_plus
    error = np.array([learned_share(p, result.state, a, w * RPM) - pedal_map(p, a, w * RPM)
                      for a, w in zip(alpha[pressed], rpm[pressed])])
    assert pressed.sum() > 10_000
    assert np.sqrt(np.mean(error ** 2)) <= 0.005 and np.percentile(np.abs(error), 95) <= 0.01


def test_the_learned_regeneration_is_our_reg3_curves_where_the_nedc_brakes(nedc):
    result, p = nedc
    s = result.state
    for phase in (1, 2):
        for j, rpm in enumerate(CAL.driver.learn.regen_speed_rpm):
            if 1200.0 <= rpm <= 2500.0:          # where the NEDC's decelerations regenerate, away from the limits
                assert s["learned_regen"][phase - 1, j] == pytest.approx(phase_torque(p, rpm * RPM, phase), abs=0.5)


def test_learning_keeps_the_paper_s_tracking_against_our_hcu(nedc):
    result, _ = nedc
    told = sim.run(load_cycle("nedc", 0.01), config.load_calibration(), RunOptions())
    assert result.distance_m == pytest.approx(told.distance_m, rel=0.002)
    assert result.fuel_kg == pytest.approx(told.fuel_kg, rel=0.01)


def test_pooling_makes_a_row_non_decreasing():
    row = np.array([0.0, 0.3, 0.2, 0.1, 0.5, 0.4, 1.0])
    monotone(row, 7)
    assert np.all(np.diff(row) >= 0) and row[1:4] == pytest.approx([0.2] * 3) and row[4:6] == pytest.approx([0.45] * 2)
    assert row.sum() == pytest.approx(2.5)          # pooling keeps the mean


def _one_cycle_records():
    r = sim.Records.of(CAL, RunOptions())
    st, c = records.new(records.STATUS), records.new(records.COMMANDS)
    st[0]["accel_pedal"], st[0]["engine_speed"], st[0]["gear_actual"], st[0]["clutch_state"] = 0.3, 200.0, 2, 2
    c[0]["driver_demand_torque"] = 40.0
    return r, st, c


def test_commands_that_are_not_the_hcus_own_teach_nothing():
    """In the ECUs' safe state (timeouts, E2E errors) the commands are substitutes, not the HCU."""
    r, st, c = _one_cycle_records()
    s = r.state[0]
    before = s["learned_phi"].copy()
    s["commands_valid"] = False
    for _ in range(50):
        learn_hcu(r.params[0], s, st[0], c[0])
    assert s["learned_pedal_updates"] == 0 and np.array_equal(s["learned_phi"], before)
    s["commands_valid"] = True
    for _ in range(50):
        learn_hcu(r.params[0], s, st[0], c[0])
    assert s["learned_pedal_updates"] > 0 and not np.array_equal(s["learned_phi"], before)


def test_an_hcu_that_stops_regenerating_is_followed_and_nothing_diverges():
    """40 N m learned, then the HCU regenerates nothing (regeneration off, SoC window full): the
    estimate falls below a tenth within 600 observations (6 s of braking at one speed) and stays
    bounded, its variance below the prior."""
    r, _, _ = _one_cycle_records()
    p, s = r.params[0], r.state[0]
    n = len(CAL.driver.learn.regen_speed_rpm)

    def read(omega):
        return curve(n, p["driver_learn_regen_speed_rad_s"], s["learned_regen"][1], omega)

    for _ in range(300):
        learn_regen(p, s, 200.0, 2, 40.0)
    assert read(200.0) == pytest.approx(40.0, abs=0.5)
    for _ in range(600):
        learn_regen(p, s, 200.0, 2, 0.0)
    assert read(200.0) <= 4.0
    assert np.all((0.0 <= s["learned_regen"][1, :n]) & (s["learned_regen"][1, :n] <= 60.0))
    assert np.all(s["learned_regen_var"][1, :n] <= CAL.driver.learn.regen_prior_sd_Nm ** 2 + 1e-9)


def test_the_learned_tables_are_written_and_read_back(nedc, tmp_path):
    result, _ = nedc
    path = write_learned_hcu(tmp_path, CAL, result.state, "offline, nedc")
    known = hcu_knowledge(config.load_calibration(), path)            # a valid HCU description
    assert known.hcu.pedal.map_alpha == CAL.driver.learn.alpha and known.driver.common.knows_pedal_map
    fresh = sim.Records.of(CAL, RunOptions()).state[0]
    seed_learning(CAL, fresh, f"learn:{path}")                        # a second run starts from them
    n_s, n_a = len(CAL.driver.learn.speed_rpm), len(CAL.driver.learn.alpha)
    assert fresh["learned_phi"][:n_s, :n_a] == pytest.approx(result.state["learned_phi"][:n_s, :n_a], abs=1e-5)
    assert fresh["learned_regen"][:, :8] == pytest.approx(result.state["learned_regen"][:, :8], abs=1e-3)


def test_offline_the_driver_knows_or_learns_our_hcu_nothing_else():
    with pytest.raises(SimulationError, match="offline the HCU is ours"):
        hcu_knowledge(config.load_calibration(), "linear", offline=True)


def test_simulate_learn_writes_the_learned_hcu(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "isg_hil.cli", "simulate", "--to", "200", "--hcu-knowledge", "learn",
                           "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "pedal-map and" in (out / "learned_hcu.toml").read_text()
    again = subprocess.run([sys.executable, "-m", "isg_hil.cli", "simulate", "--to", "10", "--hcu-knowledge",
                            f"learn:{tmp_path / 'missing.toml'}", "--out", str(tmp_path / "b"), "--quiet"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and "no such HCU description" in again.stderr and "Traceback" not in again.stderr
