"""Print the WLTC figures of docs/results.md from the runs that tools/paper_figures.sh made in runs/paper/:
the figures 9/10/21 switch counts (a markdown table) and why the hybrid saves less there (mean brake
efficiency and fuel at zero output, from the 20 Hz timeseries). Table 3 on the WLTC is
tools/table3_extended.py's."""

import csv
import json
import sys
from pathlib import Path

import numpy as np

from isg_hil import config

LHV_J_PER_KG = config.load_calibration().ems.fuel_lhv_J_per_kg

runs = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/paper")


def summary(name: str) -> dict:
    return json.loads((runs / name / "summary.json").read_text())


print("| driver, regeneration (whole WLTC class 3b) | pedal switches | per min | speed RMS | outside band | NEDC 0-100 s |")
print("|---|---|---|---|---|---|")
for name, label, nedc in [("wltc_pi_reg3", "conventional PI, REG3 (as fig. 9)", "fig9_pi_reg3"),
                          ("wltc_pi_off", "conventional PI, off (as fig. 10)", "fig10_pi_off"),
                          ("wltc_lookahead_reg3", "rule-based look-ahead, REG3 (as fig. 21)", "fig21_lookahead_reg3")]:
    s, n = summary(name), summary(nedc)
    print(f"| {label} | {s['pedal']['switches']} | {s['pedal']['switches_per_min']:.1f} | "
          f"{s['speed_error_kmh']['rms']:.2f} km/h | {s['speed_error_kmh']['outside_tolerance_s']:.1f} s | "
          f"{n['pedal']['switches']} switches |")
print()
# why the hybrid saves less on the WLTC (docs/results.md): fuel burnt at zero output and mean brake efficiency
for name in ("base13", "wltc_base13", "nedc_torquesplit", "wltc_torquesplit"):
    with (runs / name / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    torque = np.array([float(r["engine_torque_Nm"]) for r in rows])
    speed = np.array([float(r["engine_speed_rpm"]) for r in rows]) * np.pi / 30.0
    fuel = np.array([float(r["fuel_rate_g_s"]) for r in rows])
    power = np.clip(torque * speed, 0.0, None)
    print(f"{name}: mean brake efficiency {power.sum() / (fuel.sum() / 1000.0 * LHV_J_PER_KG):.3f}, "
          f"fuel at zero output {fuel[power <= 0].sum() / fuel.sum():.3f} of the total")
