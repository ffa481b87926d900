"""Trace tools: convert between candump, ASC and BLF without changing a decoded signal; diff."""

import subprocess
import sys
from pathlib import Path

import can
import pytest

from isg_hil.bus.codec import BusContract
from isg_hil.bus.trace import TraceWriter, convert_trace, decode_frames
from isg_hil.signals import HcuCommands, VehicleStatus

ROOT = Path(__file__).resolve().parents[1]
CONTRACT = BusContract()


def synthetic_trace(path: Path, seconds: float = 2.0, soc_step: float = 0.0, t0: float = 1_800_000_000.0,
                    jitter_s: float = 0.0) -> Path:
    """Every DBC message at its cycle time, with signals that move, as a bench would write it;
    `jitter_s` moves each frame by up to that much (a second recording of the same run)."""
    import random

    rng = random.Random(7)
    writer = TraceWriter(path)
    status, cmd = VehicleStatus(), HcuCommands()
    for k in range(int(seconds / 0.01)):
        status.vehicle_speed, status.soc = k * 0.01, 0.55 + soc_step * k / 100
        status.engine_speed, cmd.isg_torque_request = 80 + k * 0.5, -20 + (k % 40)
        for i, codec in enumerate(CONTRACT.status + CONTRACT.commands):
            if k % int(round(codec.cycle_s / 0.01)):
                continue
            source = cmd if codec.sender == "HCU" else status
            writer.write(can.Message(timestamp=t0 + k * 0.01 + i * 1e-4 + rng.uniform(0.0, jitter_s),
                                     arbitration_id=codec.frame_id,
                                     data=codec.encode(source, k), is_extended_id=False))
    writer.close()
    return path


def signals(path):
    return [(name, values) for _, name, values in decode_frames(path, CONTRACT)]


@pytest.mark.parametrize("fmt", [".asc", ".blf"])
def test_a_trace_converted_and_back_decodes_to_the_same_signals(tmp_path, fmt):
    original = synthetic_trace(tmp_path / "t.log")
    middle, back = tmp_path / f"t{fmt}", tmp_path / "back.log"
    n = convert_trace(original, middle)
    assert convert_trace(middle, back) == n > 1000
    assert signals(middle) == signals(original) == signals(back)
    t_a = [t for t, _, _ in decode_frames(original, CONTRACT)]
    t_b = [t for t, _, _ in decode_frames(back, CONTRACT)]
    assert max(abs((a - t_a[0]) - (b - t_b[0])) for a, b in zip(t_a, t_b)) < 1e-5      # relative times kept


def isg_hil(*args):
    return subprocess.run([sys.executable, "-m", "isg_hil.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_diff_passes_on_equal_traces_and_names_the_signal_that_differs(tmp_path):
    a = synthetic_trace(tmp_path / "a.log")
    b = synthetic_trace(tmp_path / "b.log", soc_step=0.001)        # SoC drifts by 0.1 %/s in b
    # the same run recorded again: another start time, every frame up to 2 ms late
    again = synthetic_trace(tmp_path / "again.log", t0=1_800_000_123.4, jitter_s=0.002)
    assert again.read_bytes() != a.read_bytes()
    same = isg_hil("trace", "diff", str(a), str(again))
    assert same.returncode == 0, same.stdout + same.stderr
    proc = isg_hil("trace", "diff", str(a), str(b), "--json")
    assert proc.returncode == 1, proc.stderr
    import json

    failed = {d["signal"] for d in json.loads(proc.stdout) if not d["ok"]}
    assert failed == {"Soc"}
    loose = isg_hil("trace", "diff", str(a), str(b), "--tol", "Soc=1.0")
    assert loose.returncode == 0, loose.stdout


def test_convert_refuses_an_unknown_format_and_overwriting_its_input(tmp_path):
    a = synthetic_trace(tmp_path / "a.log", seconds=0.2)
    for target, words in ((tmp_path / "a.xyz", "unknown trace format"), (a, "overwrite the input")):
        proc = isg_hil("trace", "convert", str(a), str(target))
        assert proc.returncode == 2 and words in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


def test_plot_from_a_trace_and_trace_plot_write_their_figures(tmp_path):
    a = synthetic_trace(tmp_path / "a.log")
    proc = isg_hil("plot", str(a), "--out", str(tmp_path / "fig"), "--format", "png", "--format", "svg")
    assert proc.returncode == 0, proc.stderr
    assert {p.name for p in (tmp_path / "fig").iterdir()} == {"run.png", "run.svg", "operating_points.png",
                                                               "operating_points.svg"}
    proc = isg_hil("trace", "plot", str(a), "VehicleSpeed", "Soc", "--out", str(tmp_path / "s.png"))
    assert proc.returncode == 0 and (tmp_path / "s.png").stat().st_size > 10_000, proc.stderr
    bad = isg_hil("trace", "plot", str(a), "NoSuchSignal")
    assert bad.returncode == 2 and "no signal NoSuchSignal" in bad.stderr


@pytest.mark.parametrize("channel", ["can0", "vcan0", "1"])
def test_a_candump_line_is_the_one_python_can_writes(tmp_path, channel):
    """TraceWriter formats candump lines itself (`write`, `write_frame`), byte for byte as
    python-can's CanutilsLogWriter: standard, extended, remote and error frames, received and sent,
    empty payloads, a stamp before the first (python-can clamps it)."""
    from isg_hil.bus.wire import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE

    frames = [(100.25, 0x0C0, 0, bytes.fromhex("7a00310c00000200"), False),
              (100.2, 0x123, 0, b"", True),                                  # earlier than the first
              (100.5, 0x1ABCDEF0, FLAG_EXTENDED, bytes([1, 2, 3]), True),
              (100.75, 0x321, FLAG_REMOTE, bytes(4), True),
              (100.75, 0x1ABCDEF1, FLAG_EXTENDED | FLAG_REMOTE, bytes(2), False),
              (101.0, 0x0, FLAG_ERROR, bytes(8), True),
              (1_798_093_879.811428, 0x7FF, 0, bytes(range(8)), False)]
    ours, theirs = TraceWriter(tmp_path / "ours.log", channel=channel), can.CanutilsLogWriter(tmp_path / "theirs.log",
                                                                                              channel=channel)
    for k, (stamp, frame_id, flags, data, rx) in enumerate(frames):
        msg = can.Message(timestamp=stamp, arbitration_id=frame_id, is_extended_id=bool(flags & FLAG_EXTENDED),
                          is_remote_frame=bool(flags & FLAG_REMOTE), is_error_frame=bool(flags & FLAG_ERROR),
                          dlc=len(data), data=None if flags & FLAG_REMOTE else data, is_rx=rx, check=False)
        theirs.on_message_received(msg)
        if k % 2:
            ours.write(msg)
        else:
            ours.write_frame(stamp, frame_id, flags, data, rx)
    ours.close()
    theirs.stop()
    assert ours.frames == len(frames)
    assert (tmp_path / "ours.log").read_text() == (tmp_path / "theirs.log").read_text()
