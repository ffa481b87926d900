"""Print why the hybrid saves less on the WLTC than on the NEDC (docs/results.md): mean brake efficiency
and the share of fuel burnt at zero output, from the 20 Hz timeseries of the runs that
tools/paper_figures.sh made in runs/paper/. The tables of that page are isg_hil.studies.paper_tables's."""

import csv
import sys
from pathlib import Path

import numpy as np

from isg_hil import config

LHV_J_PER_KG = config.load_calibration().ems.fuel_lhv_J_per_kg

runs = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/paper")
for name in ("base13", "wltc_base13", "nedc_torquesplit", "wltc_torquesplit"):
    with (runs / name / "timeseries.csv").open() as f:
        rows = list(csv.DictReader(f))
    torque = np.array([float(r["engine_torque_Nm"]) for r in rows])
    speed = np.array([float(r["engine_speed_rpm"]) for r in rows]) * np.pi / 30.0
    fuel = np.array([float(r["fuel_rate_g_s"]) for r in rows])
    power = np.clip(torque * speed, 0.0, None)
    print(f"{name}: mean brake efficiency {power.sum() / (fuel.sum() / 1000.0 * LHV_J_PER_KG):.3f}, "
          f"fuel at zero output {fuel[power <= 0].sum() / fuel.sum():.3f} of the total")
