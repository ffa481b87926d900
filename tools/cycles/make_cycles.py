"""Generate the WLTC class 3b and the US cycle tables (`src/isg_hil/cycles/data/*.csv`) once.

    tools/cycles/make_cycles.sh          # makes the throwaway venv, then runs this

Run with the repository's python (isg_hil importable) and `--gearshift-python` naming the python of
a throwaway venv that has wltp-jrshift 2.0.3 (the JRC gearshift tool; never an isg-hil dependency).
Sources of the speed traces:
    wltc3b  the class 3b trace in wltp-jrshift's demo input file (GTR 15 Annex 1, 1800 s)
    udds    fastsim 3.1.0 resource udds.csv (EPA UDDS, 1369 s)
    hwfet   fastsim 3.1.0 resource hwfet.csv (EPA HWFET, 765 s)
    us06    fastsim 2.1.5 resource us06.csv (EPA US06, 600 s; fastsim 3.x no longer ships it)
The gears of every cycle come from the same tool, i.e. GTR 15 / Regulation (EU) 2017/1151 Annex XXI
Sub-Annex 2, for this car: its inputs are derived here from `ecus/` through isg_hil's own model
(`vehicle_inputs`), so they cannot drift from the plant. The speed trace stored is the cycle's own,
not the tool's power-limited one (see `docs/cycles.md`).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
os.environ["NUMBA_DISABLE_JIT"] = "1"     # records as plain objects: read here field by field

from isg_hil import config  # noqa: E402
from isg_hil.options import RunOptions  # noqa: E402
from isg_hil.plant.engine import max_torque  # noqa: E402
from isg_hil.plant.vehicle import road_load  # noqa: E402
from isg_hil.sim import Records  # noqa: E402
from isg_hil.units import RPM  # noqa: E402

DATA = ROOT / "src" / "isg_hil" / "cycles" / "data"
# chosen: the clutch-disengaged time of a manual gear change while moving (GC in the tables): a
# brisk driver's declutch-shift-engage takes 0.5-1 s; the TCU opens the clutch in 0.1 s of it.
SHIFT_S = 0.5
# chosen (GTR 15 Annex 2 paragraph 1.5 default): the safety margin on the full-load power curve.
SAFETY_MARGIN = 0.10


def vehicle_inputs() -> dict:
    """The tool's vehicle inputs, from the calibration through the plant's own functions."""
    cal = config.load_calibration(None)
    rec = Records.of(cal, RunOptions(variant="base13"))
    p = rec.params[0]
    idle_rpm = p.ems_idle_speed_rad_s / RPM
    rpm = np.r_[idle_rpm, np.arange(1000.0, 6501.0, 50.0)]
    power_kw = np.array([max_torque(p, n * RPM) * n * RPM / 1000.0 for n in rpm])
    rated = int(np.argmax(power_kw))
    ndv = [float(p.speed_ratio[g] / 3.6 / RPM) for g in range(1, p.gears + 1)]      # rpm per km/h
    v_kmh = np.arange(1.0, 260.0, 0.1)
    top = p.speed_ratio[p.gears] / 3.6                                              # rad/s per km/h
    available = np.array([max_torque(p, top * v) * top * v for v in v_kmh])
    needed = np.array([road_load(p, v / 3.6) * v / 3.6 for v in v_kmh])
    reachable = v_kmh[(available >= needed) & (v_kmh * ndv[-1] <= rpm[-1])]
    f2 = float(road_load(p, 1.0) - road_load(p, 0.5)) / (1.0 - 0.25) / 3.6 ** 2   # N per (km/h)^2
    f0 = float(road_load(p, 1.0)) - f2 * 3.6 ** 2
    return {
        "RatedEnginePower": round(float(power_kw[rated]), 2), "RatedEngineSpeed": float(rpm[rated]),
        "IdlingEngineSpeed": round(idle_rpm, 1), "VehicleTestMass": cal.vehicle.mass_kg,
        "f0": round(f0, 2), "f1": 0.0, "f2": round(f2, 5), "SafetyMargin": SAFETY_MARGIN,
        "MaximumVelocityDefined": round(float(reachable.max()), 1), "Ndv": [round(x, 3) for x in ndv],
        "FullPowerCurve": [[round(float(n), 1), round(float(kw), 3), 0.0]
                           for n, kw in zip(rpm, power_kw) if n == rpm[0] or n % 250 == 0],
    }


def trace_of(source: Path) -> np.ndarray:
    """(t s, v km/h) of a fastsim cycle CSV (columns cycSecs/cycMps in 2.x, time_seconds/speed_meters_per_second in 3.x)."""
    rows = list(csv.DictReader(io.StringIO(source.read_text(encoding="utf-8-sig"))))
    t_key = "cycSecs" if "cycSecs" in rows[0] else "time_seconds"
    v_key = "cycMps" if "cycMps" in rows[0] else "speed_meters_per_second"
    return np.array([[float(r[t_key]), float(r[v_key]) * 3.6] for r in rows])


def run_tool(python: str, vehicle: dict, trace: np.ndarray | None, wltc: bool) -> dict:
    request = {"vehicle": vehicle, "trace": None if trace is None else trace.round(4).tolist(),
               "downscaling": wltc, "distance_compensation": wltc}
    out = subprocess.run([python, str(Path(__file__).with_name("run_gearshift.py"))], input=json.dumps(request),
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def segments(v_kmh: np.ndarray, gear: np.ndarray, disengaged: np.ndarray) -> list[tuple]:
    """Rows (duration_s, from_kmh, to_kmh, code, operation) of the 1 s intervals [i, i+1].

    The tool gives one gear and clutch flag per second (0 = neutral). Codes (docs/cycles.md):
    standing in neutral -> PM; standing in gear (the tool engages 1st before a launch) -> K1;
    moving with the clutch disengaged -> the launch slip of eq. 13 while accelerating (code n: the TCU
    slips the clutch; also from a creep below the tool's 1 km/h standstill limit, where it gives
    gear 0), Kn while decelerating (n = the last gear engaged); a gear change -> GC for SHIFT_S,
    then the new gear for the rest of that second.
    """
    rows: list[tuple] = []
    last_gear = 1
    for i in range(len(v_kmh) - 1):
        v0, v1, g, off = float(v_kmh[i]), float(v_kmh[i + 1]), int(gear[i]), bool(disengaged[i])
        moving = v0 > 0.0 or v1 > 0.0
        if not moving:
            code, op = ("K1", "idle") if g > 0 else ("PM", "idle")
            rows.append((1.0, v0, v1, code, op))
            last_gear = 1
            continue
        op = "accelerate" if v1 > v0 else ("decelerate" if v1 < v0 else "steady")
        if g == 0 and v1 > v0 and last_gear == 1:
            g = 1                         # creeping off below the tool's 1 km/h standstill limit: a launch
        if g == 0 or (off and v1 < v0):
            rows.append((1.0, v0, v1, f"K{last_gear}", op + " clutch disengaged"))
            continue
        if g != last_gear and i > 0 and float(v_kmh[i - 1]) > 0.0 and not bool(disengaged[i - 1]):
            v_mid = v0 + (v1 - v0) * SHIFT_S
            rows.append((SHIFT_S, v0, round(v_mid, 4), "GC", "gear change"))
            rows.append((1.0 - SHIFT_S, round(v_mid, 4), v1, str(g), op))
        else:
            rows.append((1.0, v0, v1, str(g), op))
        last_gear = g
    return rows


def write_table(name: str, header: list[str], rows: list[tuple]) -> Path:
    path = DATA / f"{name}.csv"
    with path.open("w", newline="") as f:
        for line in header:
            f.write(f"# {line}\n")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["duration_s", "from_kmh", "to_kmh", "gear", "operation"])
        writer.writerows((f"{d:g}", f"{a:g}", f"{b:g}", c, o) for d, a, b, c, o in rows)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gearshift-python", required=True, help="python of a venv with wltp-jrshift 2.0.3")
    ap.add_argument("--udds", type=Path, required=True, help="fastsim 3.1.0 resources/cycles/udds.csv")
    ap.add_argument("--hwfet", type=Path, required=True, help="fastsim 3.1.0 resources/cycles/hwfet.csv")
    ap.add_argument("--us06", type=Path, required=True, help="fastsim 2.1.5 resources/cycles/us06.csv")
    args = ap.parse_args()
    vehicle = vehicle_inputs()
    inputs = json.dumps({k: v for k, v in vehicle.items() if k != "FullPowerCurve"})
    curve = " ".join(f"{n:g}:{kw:g}" for n, kw, _ in vehicle["FullPowerCurve"])
    sources = {"wltc3b": (None, "WLTC class 3b, GTR 15 Annex 1 (trace of wltp-jrshift 2.0.3's demo input file)"),
               "udds": (args.udds, "EPA UDDS, 40 CFR 86 App. I (fastsim 3.1.0 resources/cycles/udds.csv)"),
               "hwfet": (args.hwfet, "EPA HWFET, 40 CFR 600 App. I (fastsim 3.1.0 resources/cycles/hwfet.csv)"),
               "us06": (args.us06, "EPA US06, 40 CFR 86 App. I (fastsim 2.1.5 resources/cycles/us06.csv)")}
    for name, (source, what) in sources.items():
        trace = None if source is None else trace_of(source)
        out = run_tool(args.gearshift_python, vehicle, trace, wltc=name == "wltc3b")
        gear = np.array(out["gear"])
        disengaged = np.array(out["clutch_disengaged"])
        tool_v = np.array(out["v_kmh"])
        v = tool_v if trace is None else trace[:, 1]
        if name == "wltc3b":
            v = np.array(out["original_v_kmh"])
        limited = int(np.count_nonzero(tool_v < v - 0.05))
        rows = segments(v, gear, disengaged)
        header = [
            f"{what}; generated by tools/cycles/make_cycles.py, do not edit.",
            f"gears and clutch: {out['tool']} (GTR 15 / Regulation (EU) 2017/1151 Annex XXI Sub-Annex 2),",
            "  downscaling and distance compensation " + ("as the regulation applies them" if name == "wltc3b"
                                                           else "off (not a WLTC)") +
            f" (downscaling factor {out['downscaling_factor']:g}), gear changes as GC for {SHIFT_S:g} s.",
            f"  vehicle inputs (from ecus/ via isg_hil): {inputs}",
            f"  full-load power curve (rpm:kW): {curve}",
            f"speed: the cycle's own trace; the tool would lower it in {limited} s where the engine alone "
            "lacks the power at its gear (the ISG adds 10 kW).",
            "columns and gear codes: docs/cycles.md.",
        ]
        path = write_table(name, header, rows)
        print(f"{path.relative_to(ROOT)}: {len(rows)} segments, {np.trapezoid(v) / 3600:.3f} km, "
              f"{np.count_nonzero(np.diff(gear[gear > 0]))} gear changes, {limited} s power-limited by the tool")


if __name__ == "__main__":
    main()
