"""On the bus, the bench's driver learns HCUs whose pedal maps and regeneration it is not told.

Five HCUs written from the DBC alone (tests/hcus/plain_hcu.py, public libraries only),
each with a pedal map and regeneration torques drawn at random (progressive, regressive, steep,
flat), drive NEDC 0-200 s on the embedded bus twice: the driver learning (--hcu-knowledge learn)
and the driver told the exact map (a description file written here). Learning must keep the car
in the regulation's band after the first 60 s (<= 2 % outside) with at most 1.2x the pedal
switches of exact knowledge. Each draw is two 200 s runs at 3x, over two minutes of real time: the
five are in the soak lane (`pytest -m soak tests`); the default lane tests the learner offline.

A run in which the bench did not keep time judges nothing: on a loaded host (CPU stolen by the
hypervisor, the HCU waiting for a CPU) the HCU misses frames, falls back to its safe state and the
car leaves the band whatever the driver knows. Such a run (more than MAX_SAFE_STATE_S in the safe
state) is driven again at each lower scale of SCALES; if none is clean, the test fails saying so.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isg_hil.cycles import load_cycle
from isg_hil.metrics import tolerance_band

ROOT = Path(__file__).resolve().parents[1]
PLAIN = ROOT / "tests" / "hcus" / "plain_hcu.py"
sys.path.insert(0, str(PLAIN.parent))
from plain_hcu import SHAPES  # noqa: E402  the maps the HCU runs: the exact description is written from them

SCALES = ("3", "2", "1")
MAX_SAFE_STATE_S = 1.0      # of 200 s: the HCU's safe state long enough to move the car
KINDS = ("progressive", "regressive", "steep", "flat", "progressive")
SHAPE_RANGE = {"progressive": (1.5, 2.5), "regressive": (1.5, 2.5), "steep": (1.4, 2.2), "flat": (0.65, 0.85)}


def draw(i: int) -> dict:
    """The i-th undisclosed HCU: its pedal map and regeneration (seeded: the same five every run)."""
    rng = np.random.default_rng(1000 + i)
    kind = KINDS[i]
    return {"kind": kind, "k": round(float(rng.uniform(*SHAPE_RANGE[kind])), 3),
            "regen1": round(float(rng.uniform(0.0, 12.0)), 1), "regen2": round(float(rng.uniform(15.0, 40.0)), 1),
            "min_rpm": round(float(rng.uniform(1000.0, 1300.0)))}


def description(hcu: dict) -> str:
    """The exact HCU description of a draw (the format of --hcu-knowledge FILE)."""
    alpha = np.linspace(0.0, 1.0, 16)
    row = [round(SHAPES[hcu["kind"]](float(a), hcu["k"]), 6) for a in alpha]
    low = hcu["min_rpm"]
    return (f"[pedal]\nmap_alpha = {[round(float(a), 6) for a in alpha]}\nmap_speed_rpm = [800.0, 6500.0]\n"
            f"map_phi = [{row}, {row}]\n[regen]\nspeed_rpm = [{low - 1.0}, {float(low)}, 6500.0]\n"
            f"phase1_Nm = [0.0, {hcu['regen1']}, {hcu['regen1']}]\nphase2_Nm = [0.0, {hcu['regen2']}, {hcu['regen2']}]\n")


def drive(where: Path, hcu: dict, knowledge: str) -> dict:
    """The first run of `hcu` with `knowledge` whose bench kept time, from the highest scale down."""
    tried = []
    for scale in SCALES:
        result = drive_at(where / f"at-{scale}x", hcu, knowledge, scale)
        if result["safe_state_s"] <= MAX_SAFE_STATE_S:
            return result
        tried.append(f"{scale}x: {result['safe_state_s']:.1f} s in the safe state, {result['timeouts']} peer timeouts, "
                     f"host steal {result['host_steal_pct']:.0f} %")
    pytest.fail(f"not judged: the bench did not keep time in any run ({'; '.join(tried)})")


def drive_at(where: Path, hcu: dict, knowledge: str, scale: str) -> dict:
    import sysconfig

    out = where / ("learn" if knowledge == "learn" else "exact")
    command = (f"{sys.executable} -I -S {ROOT / 'tests' / 'hcus' / 'isolated.py'} {sysconfig.get_paths()['purelib']} "
               f"{PLAIN} --pedal {hcu['kind']}:{hcu['k']} --regen1 {hcu['regen1']} --regen2 {hcu['regen2']} "
               f"--regen-min-rpm {hcu['min_rpm']}")
    proc = subprocess.run([sys.executable, "-m", "isg_hil.cli", "run", "--cycle", "nedc", "--to", "200",
                           "--time-scale", scale, "--no-ui", "--out", str(out), "--hcu-via", "socketcand",
                           "--hcu-knowledge", knowledge, "--hcu-cmd", command],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    rows = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    cycle = load_cycle("nedc", 0.01)
    low, high = tolerance_band(cycle.speed_m_s * 3.6, 0.01, cycle.tolerance_kmh)
    k = np.round(rows["t_s"] / 0.01).astype(int)
    outside = (rows["v_kmh"] < low[k]) | (rows["v_kmh"] > high[k])
    late = rows["t_s"] >= 60.0
    return {"outside_after_60_pct": 100.0 * float(outside[late].mean()), "switches": summary["pedal"]["switches"],
            "timeouts": summary["bus"]["timeouts"], "safe_state_s": summary["bus"]["safe_state_s"],
            "host_steal_pct": summary["bus"].get("host_steal_pct") or 0.0, "out": out}


@pytest.mark.soak
@pytest.mark.parametrize("i", range(len(KINDS)))
def test_the_driver_learns_an_undisclosed_hcu(tmp_path, i):
    hcu = draw(i)
    exact = tmp_path / "described.toml"
    exact.write_text(description(hcu))
    learned = drive(tmp_path, hcu, "learn")
    told = drive(tmp_path, hcu, str(exact))
    figures = f"{hcu}: learn {learned}, exact {told}"
    assert learned["outside_after_60_pct"] <= 2.0, figures
    assert learned["switches"] <= 1.2 * told["switches"], figures
    assert "pedal-map and" in (learned["out"] / "learned_hcu.toml").read_text()
