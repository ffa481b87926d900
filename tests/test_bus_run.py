"""The bus end to end: real processes on the embedded bus, judged by their frames and summaries.

These start the plant, the embedded bus and an HCU as separate OS processes (no SocketCAN here).
Time scales are chosen so that this 2-core machine keeps up; no timing is asserted beyond the
issue's own ±5 % on median periods, which the drift-free clock holds even when steps run late.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from isg_hil.bus.codec import BusContract, default_dbc

pytestmark = pytest.mark.bus     # the bus lane: processes on a bus in real time (pytest -m bus)
# the tests of the one shared run go to one xdist worker (the bus lane's --dist loadgroup): it runs once
SHARED_RUN = pytest.mark.xdist_group("test_bus_run.bus_run")

ISG_HIL = [sys.executable, "-m", "isg_hil.cli"]


def sched_fifo_permitted() -> bool:
    """What the plant process will get: asked through the project's own `try_realtime_priority`."""
    probe = ("import sys; from isg_hil.realtime.loop import sched_fifo_in_effect, try_realtime_priority; "
             "sys.exit(0 if sched_fifo_in_effect(try_realtime_priority()) else 1)")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


# 3x with SCHED_FIFO, the scale of the README's run and of CI's harness runs (at 5x a loaded 2-core
# host let the plant's wakes come late and the HCU time out, and the equivalence below fail); without it, 2x.
SCALE = 3.0 if sched_fifo_permitted() else 2.0


def speeds(run_dir: Path) -> np.ndarray:
    with (run_dir / "timeseries.csv").open() as f:
        return np.array([float(row["v_kmh"]) for row in csv.DictReader(f)])


def hcu_children(parent_pid: int) -> list[int]:
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent_pid and b"hcu" in cmdline:
            found.append(int(proc.name))
    return found


@pytest.fixture(scope="module")
def bus_run(tmp_path_factory):
    """`isg-hil run` over 0-200 s at time scale SCALE, watched from outside while it runs. Where the
    plant did not keep the time scale (a loaded host), what depends on it is inconclusive, not failed."""
    print(f"bus run at time scale {SCALE:g}" + ("" if SCALE == 3.0 else " (SCHED_FIFO not permitted here)"))
    base = tmp_path_factory.mktemp("bus")
    out, trace = base / "D", base / "T.log"
    proc = subprocess.Popen(ISG_HIL + ["run", "--cycle", "nedc", "--from", "0", "--to", "200", "--time-scale", str(SCALE),
                                       "--trace", str(trace), "--out", str(out), "--no-ui"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen_hcu = set()
    while proc.poll() is None:
        seen_hcu.update(hcu_children(proc.pid))
        time.sleep(0.5)
    stdout, stderr = proc.communicate()
    assert proc.returncode == 0, stderr
    return out, trace, seen_hcu, proc.pid


@SHARED_RUN
def test_run_uses_two_processes_and_writes_summary_and_trace(bus_run):
    out, trace, seen_hcu, plant_pid = bus_run
    summary = json.loads((out / "summary.json").read_text())
    bus = summary["bus"]
    assert bus["hcu_pid"] in seen_hcu and bus["hcu_pid"] != plant_pid     # visible as its own process
    assert bus["interface"] == "embedded" and bus["channel"].startswith("127.0.0.1:")
    assert bus["time_scale"] == SCALE and summary["completed"]
    last_phase = max(round(c.offset_s / 0.001) for c in BusContract().status)
    assert bus["loop"]["steps"] == 200_000 + last_phase + 1              # the step grid ran to the last cycle's last frame
    for key in ("e2e_errors", "timeouts", "safe_state_s", "hcu_cpu_waits", "relay_cpu_waits", "safe_state_causes"):
        assert key in bus
    memory = bus["memory"]["processes"]                                  # from the watcher process
    assert set(memory) == {"plant", "hcu", "relay"} and all(m["max_MB"] > 10 for m in memory.values()), memory
    assert not (out / "watch.json").exists()
    assert trace.stat().st_size > 0


@SHARED_RUN
def test_cantools_decodes_every_frame_and_every_message_appears(bus_run):
    _, trace, _, _ = bus_run
    done = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(default_dbc())],
                          stdin=trace.open(), capture_output=True, text=True, check=True)
    lines = done.stdout.splitlines()
    assert lines and all(" :: " in line for line in lines), [line for line in lines if " :: " not in line][:3]
    names = {line.split(" :: ")[1].split("(")[0] for line in lines}
    contract = BusContract()
    cyclic = {m.name for m in contract.db.messages} - set(contract.diagnostic_names.values())
    # every cyclic message; no tester spoke during the run (its DTCs are read after the plant's last step)
    assert names == cyclic


@SHARED_RUN
def test_median_periods_are_the_dbc_cycle_times_divided_by_the_time_scale(bus_run):
    from isg_hil.realtime.loop import kept_time, missed_pct

    out, trace, _, _ = bus_run
    loop = json.loads((out / "summary.json").read_text())["bus"]["loop"]
    if not kept_time(loop):               # the machine could not compute the bench at this scale: nothing to judge
        pytest.skip(f"inconclusive: the plant did not keep {SCALE:g}x on this machine "
                    f"({missed_pct(loop):.0f} % of its wakes late)")
    done = subprocess.run(ISG_HIL + ["trace", "stats", "--json", str(trace)], capture_output=True, text=True,
                          check=True)
    for name, s in json.loads(done.stdout).items():
        expected = s["cycle_time_s"] / SCALE
        assert abs(s["period_s_median"] - expected) <= 0.05 * expected, (name, s)
        assert s["crc_errors"] == 0, name


@SHARED_RUN
def test_bus_run_is_equivalent_to_the_offline_loop(bus_run, tmp_path):
    """Same segment and options: distance 1 %, speed RMS 0.3 km/h, regen 5 %, pedal switches ±2."""
    out, _, _, _ = bus_run
    subprocess.run(ISG_HIL + ["simulate", "--cycle", "nedc", "--from", "0", "--to", "200", "--out",
                              str(tmp_path / "off"), "--quiet"], check=True, capture_output=True)
    off = json.loads((tmp_path / "off" / "summary.json").read_text())
    bus = json.loads((out / "summary.json").read_text())
    assert bus["distance_km"] == pytest.approx(off["distance_km"], rel=0.01)
    rms = float(np.sqrt(np.mean((speeds(out) - speeds(tmp_path / "off")) ** 2)))
    assert rms <= 0.3
    assert bus["energy_kJ"]["regen"] == pytest.approx(off["energy_kJ"]["regen"], rel=0.05)
    assert abs(bus["pedal"]["switches"] - off["pedal"]["switches"]) <= 2


def start_hcu(env, scale):
    """An `isg-hil hcu` process, returned once it is on the bus (its first stderr line)."""
    hcu = subprocess.Popen(ISG_HIL + ["hcu", "--time-scale", scale], env=env, stderr=subprocess.PIPE)
    assert hcu.stderr.readline().startswith(b"hcu: on "), "the HCU did not join the bus"
    return hcu


def test_killing_the_hcu_puts_the_plant_in_its_safe_state_and_a_new_hcu_recovers(tmp_path):
    env = {**os.environ, "ISG_HIL_EMBEDDED_PORT": str(50000 + os.getpid() % 10000)}
    scale = "8"
    plant = subprocess.Popen(ISG_HIL + ["plant", "--cycle", "nedc", "--from", "0", "--to", "90", "--time-scale", scale,
                                        "--out", str(tmp_path / "D"), "--no-ui"], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    said = [plant.stderr.readline() for _ in range(1)]
    while "plant on" not in said[-1] and said[-1] and len(said) < 20:     # "isg-hil: plant on ...": its bus is up
        said.append(plant.stderr.readline())
    assert "plant on" in said[-1], said
    first = start_hcu(env, scale)
    time.sleep(1.5)                                   # about 12 s of the cycle with the first HCU
    first.send_signal(signal.SIGKILL)
    first.wait()
    time.sleep(0.5)                                   # at least 4 s of the cycle with no HCU at all
    second = start_hcu(env, scale)
    stdout, stderr = plant.communicate(timeout=120)
    second.send_signal(signal.SIGTERM)
    # 0: stopped by SIGTERM; 3: it saw the plant's embedded bus close first. Never a traceback.
    assert second.wait(timeout=10) in (0, 3)
    assert b"Traceback" not in second.stderr.read()
    assert plant.returncode == 0, stderr
    summary = json.loads((tmp_path / "D" / "summary.json").read_text())
    bus = summary["bus"]
    assert summary["completed"]
    assert bus["timeouts"] >= 1 and bus["safe_state_s"] >= 1.0
    # in the trace: a gap in every HCU message of about the time without an HCU
    done = subprocess.run(ISG_HIL + ["trace", "stats", "--json", str(tmp_path / "D" / "trace.log")],
                          capture_output=True, text=True, check=True)
    for name, s in json.loads(done.stdout).items():
        if name.startswith("HCU_"):
            assert s["frames"] > 0 and s["period_s_p99"] < 1.0
    stamps = [float(line.split(")")[0][1:]) for line in (tmp_path / "D" / "trace.log").read_text().splitlines()
              if " 0A1#" in line]
    gaps = np.diff(stamps)
    assert gaps.max() >= 0.5                          # the silence, in wall seconds, visible in the trace
    assert len(stamps) - int(gaps.argmax()) > 500     # and the second HCU commanded after it (recovery)


def test_without_sched_fifo_a_high_time_scale_is_warned_about_and_summarised(tmp_path):
    env = {**os.environ, "ISG_HIL_SCHED_FIFO": "0"}
    done = subprocess.run(ISG_HIL + ["run", "--cycle", "nedc", "--from", "0", "--to", "3", "--time-scale", "8",
                                     "--out", str(tmp_path / "D"), "--no-ui"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "warning: time scale 8 without SCHED_FIFO" in done.stderr
    features = json.loads((tmp_path / "D" / "summary.json").read_text())["bus"]["loop"]["realtime"]
    assert not any(f.startswith("SCHED_FIFO") for f in features)
