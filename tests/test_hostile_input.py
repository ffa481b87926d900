"""Hostile input where it enters: random frames at both receivers, bad scenario files, broken
traces for `trace decode`, and a plant killed with SIGKILL (its trace stays valid)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from isg_hil import config, sim
from isg_hil.bus.codec import BusContract
from isg_hil.bus.trace import read_trace
from isg_hil.shell.hcu import HcuNode
from isg_hil.testing.busview import BusView
from isg_hil.testing.scenarios import ScenarioError, load_scenarios

ROOT = Path(__file__).resolve().parents[1]
CONTRACT = BusContract()
IDS = [c.frame_id for c in CONTRACT.commands + CONTRACT.status]


class QueueBus(can.BusABC):
    """A bus whose receive side is a list of frames (what a hostile peer put on the wire)."""

    def __init__(self, frames):
        self.frames = list(frames)
        self.sent = []
        super().__init__(channel="queue")

    def _recv_internal(self, timeout):
        return (self.frames.pop(0) if self.frames else None), False

    def send(self, msg, timeout=None):
        self.sent.append(msg)


frames = st.lists(st.builds(
    lambda fid, data: can.Message(arbitration_id=fid, data=data, is_extended_id=fid > 0x7FF),
    st.one_of(st.sampled_from(IDS), st.integers(0, 0x1FFFFFFF)), st.binary(min_size=0, max_size=8)), max_size=40)


@settings(max_examples=150, deadline=None)
@given(frames)
def test_random_frames_never_crash_the_hcu_and_never_pass_unchecked(wire):
    cal = config.load_calibration()
    node = HcuNode(QueueBus(wire), CONTRACT, sim.Hcu(cal, sim.RunOptions()), 0.01)
    before = CONTRACT.status_defaults()
    node.step()                   # reads every frame the bus holds
    for codec in CONTRACT.status:
        fid = codec.frame_id
        good = [m for m in wire if m.arbitration_id == fid and len(m.data) == codec.length and codec.crc_ok(bytes(m.data))]
        if not good:                  # nothing passed its checks: nothing of it may have been used
            for b in codec.bindings:
                assert getattr(node.status, b.field) == getattr(before, b.field)


@settings(max_examples=100, deadline=None)
@given(frames)
def test_random_frames_never_crash_the_bus_view(wire):

    view = BusView(None, CONTRACT)               # the view without a live bus: feed it directly
    view.t0_wall = 0.0
    for msg in wire:
        view.on_message_received(msg)
    for name in view.by_name:
        f = view.frames(name)
        assert f["total"] >= f["invalid"]
    assert view.unknown_frames == sum(1 for m in wire if m.arbitration_id not in view.tracks
                                      and m.arbitration_id not in CONTRACT.diagnostic_names)


@pytest.mark.parametrize("text,words", [
    ("[a]\ncycle = 'nedc'\nfrom_s = 0\nto_s = 5000\n", "[a]: segment selection"),
    ("[a]\nsegments = [[1, 0, 0, 'X9', 'idle']]\n", "[a]: scenario a: segment 1 must be"),
    ("[a]\nsegments = [[1, 0, 0, 'PM', 'idle']]\nsoc = 1.5\n", "[a].soc must lie in [0, 1]"),
    ("[a]\nsegments = [[1, 0, 0, 'PM', 'idle']]\nspeed = 3\n", "[a]: unknown key 'speed'"),
    ("[a]\nsegments = [[1, 0, 0, 'PM', 'idle']]\nfaults = [{kind = 'drop', frm_s = 1}]\n", "needs at least kind and from_s"),
    ("[a]\nsegments = [[1, 0, 0, 'PM', 'idle']]\npedals = [{from_s = 2, to_s = 1, alpha = 0, beta = 0}]\n", "to_s must be after from_s"),
    ("[a\nsegments = 1\n", "not valid TOML"),
])
def test_a_bad_scenario_file_gives_one_line_naming_the_key(tmp_path, text, words):
    path = tmp_path / "scenarios.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenarios(path)
    assert words in str(err.value) and str(path) in str(err.value) and "\n" not in str(err.value)


def isg_hil(*args):
    return subprocess.run([sys.executable, "-m", "isg_hil.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_trace_decode_of_a_broken_trace_is_one_line(tmp_path):
    good = "(1.000000) can0 0C0#7A00350C00000200\n"
    cases = {"binary.log": b"\x00\xff\xfe garbage", "corrupt.log": (good * 3 + "(2.0) can0 ZZZ#\n").encode(),
             "missing.log": None, "bad.blf": b"not a blf file at all"}
    for name, data in cases.items():
        path = tmp_path / name
        if data is not None:
            path.write_bytes(data)
        proc = isg_hil("trace", "decode", str(path))
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, (name, proc.stderr)
        assert proc.stderr.count("\n") == 1 and str(path) in proc.stderr, (name, proc.stderr)


@pytest.mark.bus
def test_a_plant_killed_with_sigkill_leaves_a_trace_whose_complete_lines_are_valid(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "isg_hil.cli", "run", "--cycle", "nedc", "--from", "0", "--to",
                             "60", "--time-scale", "2", "--out", str(out), "--no-ui"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    trace = out / "trace.log"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not trace.exists() or trace.stat().st_size < 200_000):
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert len(children) >= 2                  # the HCU and the embedded bus, each in its own session
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10           # they must not outlive the plant (PR_SET_PDEATHSIG)
    while time.monotonic() < deadline and any(Path(f"/proc/{pid}").exists() and
                                              "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]
                                              for pid in children):
        time.sleep(0.1)
    survivors = [pid for pid in children if Path(f"/proc/{pid}").exists()
                 and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]
    for pid in survivors:
        os.kill(int(pid), signal.SIGKILL)
    assert not survivors, f"children outlived the killed plant: {survivors}"
    warnings = []
    frames = list(read_trace(trace, warnings.append))
    assert len(frames) > 2000
    decoded = 0
    for msg in frames:
        codec = CONTRACT.by_id.get(msg.arbitration_id)
        assert codec is not None and codec.crc_ok(bytes(msg.data))
        codec.message.decode(bytes(msg.data))
        decoded += 1
    assert decoded == len(frames)
    lines = trace.read_text().splitlines(keepends=True)
    assert len(frames) == len([l for l in lines if l.endswith("\n")])      # every complete line is a frame
