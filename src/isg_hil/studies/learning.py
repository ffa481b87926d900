"""How fast the driver learns our HCU (`isg-hil study learning`): the learned pedal map and
regeneration against our HCU's true ones after each cycle, and the tracking while it learns.

The driver starts from the linear pedal (eq. 45) and no regeneration, drives the cycle N times,
each time starting from what it learned before (the learned tables and their variances carried
over, the car and the battery reset), beside the same driver told our HCU's maps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isg_hil import config, metrics, sim
from isg_hil.cycles import load_cycle
from isg_hil.options import RunOptions

LEARNED_FIELDS = ("learned_phi", "learned_phi_var", "learned_regen", "learned_regen_var")
WINDOWS_S = (60.0, 120.0, 180.0)      # the first minutes: time outside the band up to each


def carry_over(previous):
    """A `sim.run` prepare_state that starts from `previous`'s learned tables (None: the prior)."""
    def prepare(state):
        if previous is not None:
            for name in LEARNED_FIELDS:
                state[name] = previous[name]
    return prepare


def map_errors(cal: config.Calibration, result: sim.RunResult, p) -> dict:
    """The learned Phi_hat against our Phi at the run's pressed-pedal points (20 Hz), and the
    learned phase-2 regeneration against ours at the learn grid's speeds 1200-2500 rpm."""
    from isg_hil.driver.learning import learned_share
    from isg_hil.hcu.pedal import pedal_map
    from isg_hil.hcu.regen import phase_torque
    from isg_hil.units import RPM

    rows = np.array(result.timeseries)
    alpha, rpm = rows[:, 3], rows[:, 7]
    pressed = alpha > cal.driver.common.alpha_zero_plus
    error = np.array([learned_share(p, result.state, a, w * RPM) - pedal_map(p, a, w * RPM)
                      for a, w in zip(alpha[pressed], rpm[pressed])])
    regen = [abs(float(result.state["learned_regen"][1, j]) - phase_torque(p, x * RPM, 2))
             for j, x in enumerate(cal.driver.learn.regen_speed_rpm) if 1200.0 <= x <= 2500.0]
    return {"phi_rms": float(np.sqrt(np.mean(error ** 2))) if error.size else float("nan"),
            "phi_p95": float(np.percentile(np.abs(error), 95)) if error.size else float("nan"),
            "regen2_max_Nm": max(regen) if regen else float("nan")}


def tracking(result: sim.RunResult) -> dict:
    band = metrics.tolerance_band(result.v_target * 3.6, result.cycle_s, result.cycle.tolerance_kmh)
    outside = (result.v * 3.6 < band[0]) | (result.v * 3.6 > band[1])
    t = np.arange(outside.size) * result.cycle_s
    figures = {f"outside_first_{w:g}_s": float(outside[t < w].sum() * result.cycle_s) for w in WINDOWS_S}
    figures["outside_s"] = float(outside.sum() * result.cycle_s)
    figures["switches"] = metrics.pedal_switches(result.alpha, result.beta)
    return figures


def run_study(cycle_name: str = "nedc", cycles: int = 3, ecus=None) -> list[dict]:
    """One row per cycle driven while learning, and a last row for the driver told our maps."""
    base = config.load_calibration(ecus)
    learning = config.with_overrides(base, {"driver.learn.enabled": True}, "study learning")
    cycle = load_cycle(cycle_name, 0.01)
    opts = RunOptions()
    p = sim.Records.of(learning, opts).params[0]
    rows, previous = [], None
    for i in range(cycles):
        result = sim.run(cycle, learning, opts, prepare_state=carry_over(previous))
        previous = result.state
        rows.append({"knowledge": f"learn, cycle {i + 1}", **tracking(result), **map_errors(learning, result, p)})
    told = sim.run(cycle, base, opts)
    rows.append({"knowledge": "ours (told)", **tracking(told)})
    return rows


def markdown(rows: list[dict], cycle_name: str) -> str:
    head = (f"| {cycle_name} | outside band, first 60 / 120 / 180 s | outside, whole cycle | pedal switches "
            "| Phi error at the driven points, RMS / p95 | phase-2 regeneration error, max (N m) |\n"
            "|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        firsts = " / ".join(f"{r[f'outside_first_{w:g}_s']:.2f}" for w in WINDOWS_S)
        errors = (f"{r['phi_rms']:.4f} / {r['phi_p95']:.4f} | {r['regen2_max_Nm']:.2f}" if "phi_rms" in r else "- | -")
        lines.append(f"| {r['knowledge']} | {firsts} s | {r['outside_s']:.2f} s | {r['switches']} | {errors} |")
    return head + "\n".join(lines) + "\n"


def write_outputs(rows: list[dict], cycle_name: str, out: Path) -> list[Path]:
    from isg_hil.sweeps import write_table

    out.mkdir(parents=True, exist_ok=True)
    write_table(rows, out / "learning.csv")
    (out / "learning.md").write_text(markdown(rows, cycle_name))
    return [out / "learning.csv", out / "learning.md"]
