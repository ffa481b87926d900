"""Diagnostics on a real bench: `isg-hil run` with a silent BMS, read by a UDS client that has
nothing of isg-hil (tests/hcus/plain_tester.py: python-can, can-isotp, udsoncan) through the
embedded bus's socketcand endpoint; and `isg-hil diag` clears what the run left."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.bus     # the bus lane: processes on a bus in real time (pytest -m bus)

ROOT = Path(__file__).resolve().parents[1]
ISG_HIL = [sys.executable, "-m", "isg_hil.cli"]
PLAIN_TESTER = ROOT / "tests" / "hcus" / "plain_tester.py"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def isolated(script: Path) -> list[str]:
    import sysconfig

    return [sys.executable, "-I", "-S", str(ROOT / "tests" / "hcus" / "isolated.py"), sysconfig.get_paths()["purelib"],
            str(script)]


@pytest.fixture
def running_bench(tmp_path):
    """`isg-hil run` of NEDC 0-40 s at 2x with BMS_Status silent from 4 to 5 s, on an embedded bus of
    its own well-known port (so that `isg-hil diag` finds it); yields (process, environment, out)."""
    port, socketcand_port = free_port(), free_port()
    env = {**os.environ, "ISG_HIL_EMBEDDED_PORT": str(port), "ISG_HIL_SOCKETCAND_PORT": str(socketcand_port)}
    out = tmp_path / "run"
    proc = subprocess.Popen([*ISG_HIL, "run", "--to", "40", "--time-scale", "2", "--no-ui", "--out", str(out),
                             "--fault", "drop:BMS_Status@4-5"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc, env, out
    if proc.poll() is None:
        proc.terminate()
    proc.communicate(timeout=60)


def poll(command, env, until, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while True:
        done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        if until(done) or time.monotonic() > deadline:
            return done
        time.sleep(0.5)


def test_a_client_without_isg_hil_reads_the_dtc_of_a_silent_bms_through_socketcand(running_bench):
    proc, env, out = running_bench
    socketcand = {"CAN_INTERFACE": "socketcand", "CAN_CHANNEL": "vcan0",
                  "CAN_CONFIG": json.dumps({"host": "127.0.0.1", "port": int(env["ISG_HIL_SOCKETCAND_PORT"])})}
    done = poll([*isolated(PLAIN_TESTER), "--mask", "0x08"], {**env, **socketcand},
                lambda d: "U0111-87" in d.stdout)
    assert "U0111-87" in done.stdout, done.stdout + done.stderr
    assert "VIN ISGHIL1P1SHEN2010" in done.stdout
    cleared = subprocess.run([*ISG_HIL, "diag", "clear"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert cleared.returncode == 0 and "cleared all DTCs" in cleared.stdout, cleared.stdout + cleared.stderr
    listed = subprocess.run([*ISG_HIL, "diag", "dtc", "--mask", "0x08"], cwd=ROOT, env=env, capture_output=True,
                            text=True, timeout=60)
    assert "no DTC matches status mask 0x08" in listed.stdout, listed.stdout + listed.stderr
    stdout, _ = proc.communicate(timeout=120)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["bus"]["hcu_dtcs"] == {"dtcs": []}, summary["bus"]["hcu_dtcs"]       # cleared, not back
    assert summary["bus"]["faults"][0]["kind"] == "drop"
    assert "HCU DTCs at the end (read over UDS)" in stdout
    decoded = subprocess.run([*ISG_HIL, "trace", "decode", str(out / "trace.log")], cwd=ROOT, capture_output=True,
                             text=True, timeout=120).stdout
    for line in ("HCU_DiagRequest isotp=single uds=ReadDataByIdentifier request",
                 "HCU_DiagResponse isotp=consecutive uds=ReadDataByIdentifier response",     # the VIN: multi-frame
                 "HCU_DiagRequest isotp=single uds=ClearDiagnosticInformation request",
                 "HCU_DiagResponse isotp=single uds=ClearDiagnosticInformation response"):
        assert line in decoded, line


def test_diag_without_a_bench_says_so_in_one_line(tmp_path):
    env = {**os.environ, "ISG_HIL_EMBEDDED_PORT": str(free_port())}
    done = subprocess.run([*ISG_HIL, "diag", "dtc"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "no embedded bus" in done.stderr, done.stderr
    bad = subprocess.run([*ISG_HIL, "diag", "clear", "X123"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "not a DTC" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr
    bad = subprocess.run([*ISG_HIL, "run", "--fault", "drop:NoSuch@1", "--to", "1"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "message must be one the bench sends" in bad.stderr, bad.stderr
