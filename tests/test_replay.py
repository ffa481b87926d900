"""`isg-hil replay`: our HCU matches its own recording; an HCU with a changed SoC handling does not."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.bus,   # the bus lane: processes on a bus in real time (pytest -m bus)
              pytest.mark.xdist_group("test_replay.recording")]   # one worker: the recording is made once

ROOT = Path(__file__).resolve().parents[1]
ISG_HIL = [sys.executable, "-m", "isg_hil.cli"]
TOLERANCES = ["--tol", "IsgTorqueRequest=5", "--tol", "EngineTorqueRequest=5", "--tol", "DriverDemandTorque=5",
              "--tol", "EngineSpeedRequest=50", "--allow", "0.02"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("recording")
    subprocess.run(ISG_HIL + ["run", "--cycle", "nedc", "--from", "0", "--to", "60", "--time-scale", "3",
                              "--soc", "0.5", "--out", str(out), "--no-ui"], cwd=ROOT, check=True, capture_output=True, timeout=300)
    return out / "trace.log"


def replay(trace, *extra):
    proc = subprocess.run(ISG_HIL + ["replay", str(trace), "--json", *TOLERANCES, *extra], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    return proc.returncode, (json.loads(proc.stdout) if proc.stdout.strip().startswith("[") else []), proc.stderr


def test_our_hcu_reproduces_its_own_recording(recording):
    code, diffs, err = replay(recording)
    assert code == 0, [d for d in diffs if not d["ok"]] or err
    assert all(d["compared"] > 5000 for d in diffs)


def test_a_changed_hcu_is_caught_signal_by_signal(recording):
    # it plans as if the SoC were 57.5 %; the recording started at 50 %, where the torque split charges
    faulty = f"{sys.executable} {ROOT / 'tests' / 'hcus' / 'faulty_hcu.py'} --fault ignore_soc_window"
    code, diffs, err = replay(recording, "--hcu-cmd", faulty)
    assert code == 1, err
    failed = {d["signal"] for d in diffs if not d["ok"]}
    assert "IsgTorqueRequest" in failed
    assert {"GearRequest", "ContactorRequest"}.isdisjoint(failed)      # the rest of the HCU is unchanged


def test_a_trace_cut_mid_line_replays_its_complete_lines_and_a_corrupt_one_is_one_line(recording, tmp_path):
    lines = recording.read_text().splitlines(keepends=True)
    cut = tmp_path / "cut.log"
    cut.write_text("".join(lines[: len(lines) // 2]) + lines[len(lines) // 2][:17])      # killed mid-line
    code, diffs, err = replay(cut, "--time-scale", "3")        # no summary.json beside it to say so
    assert code == 0 and f"the last line ({len(lines) // 2 + 1}) is cut short" in err, [d for d in diffs if not d["ok"]] or err
    assert all(d["compared"] > 2000 for d in diffs)

    corrupt = tmp_path / "corrupt.log"
    corrupt.write_text("".join(lines[:100]) + "this is not a candump line\n" + "".join(lines[100:200]))
    proc = subprocess.run(ISG_HIL + ["replay", str(corrupt)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert f"{corrupt}: line 101 is not a candump -L line" in proc.stderr
