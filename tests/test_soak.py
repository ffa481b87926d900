"""A soak of the bus: five NEDCs back to back on the embedded bus at 10x, about 10 minutes.

Not in the default suite (`pytest -m soak tests/test_soak.py` runs it). It runs the command a user
would (`isg-hil run --cycle nedc --repeat 5 --time-scale 10 --trace soak.log`) and judges the run by
its own summary and trace: resident memory of the plant, HCU and relay processes grows by at most
5 % after the first cycle; every frame the summary counts as sent (by the plant) or received (from
the HCU) is in the trace, none lost; the SoC balances over the five cycles as it does offline.
The figures go to `soak.json` beside the run and are printed (docs/bus.md, "Soak").
"""

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from isg_hil.bus.codec import BusContract

ROOT = Path(__file__).resolve().parents[1]
ISG_HIL = [sys.executable, "-m", "isg_hil.cli"]
MAX_GROWTH_PCT = 5.0
SOC_AS_OFFLINE = 0.01          # end SoC on the bus vs offline: the bus run's timing differs by a few ms


def traced_frames(trace: Path) -> Counter:
    """Frames per arbitration id in a candump -L trace (`(t) can0 1A0#0011... [T|R]`)."""
    counts = Counter()
    with trace.open() as f:
        for line in f:
            parts = line.split()
            if len(parts) >= 3 and "#" in parts[2]:
                counts[int(parts[2].split("#", 1)[0], 16)] += 1
    return counts


@pytest.mark.soak
def test_five_nedcs_on_the_bus_keep_memory_frames_and_soc(tmp_path):
    out, trace = tmp_path / "soak", tmp_path / "soak.log"
    proc = subprocess.run(ISG_HIL + ["run", "--cycle", "nedc", "--repeat", "5", "--time-scale", "10",
                                     "--trace", str(trace), "--out", str(out), "--no-ui"],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    bus = summary["bus"]
    assert summary["completed"]

    memory = bus["memory"]["processes"]
    assert set(memory) == {"plant", "hcu", "relay"}, memory.keys()
    growth = {name: m["growth_pct"] for name, m in memory.items()}

    contract = BusContract()
    counts = traced_frames(trace)
    lost = {}
    for name, m in bus["messages"].items():
        expected = m["sent"] + m["received"]
        seen = counts.get(contract.db.get_message_by_name(name).frame_id, 0)
        if seen != expected:
            lost[name] = expected - seen

    offline = subprocess.run(ISG_HIL + ["simulate", "--cycle", "nedc", "--repeat", "5", "--out", str(tmp_path / "off"),
                                        "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert offline.returncode == 0, offline.stderr[-2000:]
    soc_offline = json.loads((tmp_path / "off" / "summary.json").read_text())["soc"]
    figures = {"wall_s": summary["wall_s"], "memory_growth_pct": growth,
               "memory_max_MB": {n: m["max_MB"] for n, m in memory.items()},
               "frames_traced": sum(counts.values()), "frames_lost": lost,
               "soc": summary["soc"], "soc_offline": soc_offline,
               "timeouts": bus["timeouts"], "safe_state_s": bus["safe_state_s"],
               "bench_stalls": len(bus["bench_stalls"]),
               "worst_stall_ms": max((e[2] for e in bus["bench_stalls"]), default=0.0)}
    (out / "soak.json").write_text(json.dumps(figures, indent=2))
    print(json.dumps(figures))

    assert all(g <= MAX_GROWTH_PCT for g in growth.values()), growth
    assert not lost, f"frames counted in the summary but not in the trace: {lost}"
    assert abs(summary["soc"]["end"] - soc_offline["end"]) <= SOC_AS_OFFLINE, (summary["soc"], soc_offline)
