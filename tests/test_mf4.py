"""MF4 (ASAM MDF4) traces and timeseries.mf4: every frame and every decoded signal survives
.log -> .mf4 -> .log; the trace tools read .mf4; a run's timeseries.mf4 holds physical signals
with units; a killed run leaves a valid part log; without asammdf a one-line error names the extra."""

import os
import signal
import subprocess
import sys
import time

import can
import pytest

from isg_hil.bus import mf4
from isg_hil.bus.trace import TraceError, TraceWriter, convert_trace, decode_frames, read_trace

from test_trace_tools import CONTRACT, ROOT, isg_hil, signals, synthetic_trace

pytestmark = pytest.mark.skipif(not mf4.available(), reason="the mf4 extra (asammdf) is not installed")


def frames(path):
    return [(round(m.timestamp, 6), m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
            for m in read_trace(path)]


def test_log_to_mf4_and_back_keeps_every_frame_and_every_signal(tmp_path):
    original = synthetic_trace(tmp_path / "t.log")
    extra = TraceWriter(tmp_path / "odd.log")
    extra.write(can.Message(timestamp=1_800_000_003.0, arbitration_id=0x1ABCDE01, data=b"\x01\x02", is_extended_id=True))
    extra.write(can.Message(timestamp=1_800_000_003.1, arbitration_id=0x123, is_remote_frame=True, dlc=3,
                            is_extended_id=False))
    extra.close()
    both = tmp_path / "both.log"
    both.write_text(original.read_text() + (tmp_path / "odd.log").read_text())
    middle, back = tmp_path / "t.mf4", tmp_path / "back.log"
    n = convert_trace(both, middle)
    assert convert_trace(middle, back) == n > 1000
    assert sorted(frames(back)) == sorted(frames(both))           # MDF groups frames by kind, not by time
    assert signals(back)[:n - 2] == signals(original)             # the data frames come back in their order
    assert back.read_text().splitlines()[0].split()[1] == "can0"  # channel numbering kept


def test_the_trace_tools_read_mf4(tmp_path):
    trace = convert_trace(synthetic_trace(tmp_path / "t.log"), tmp_path / "t.mf4") and tmp_path / "t.mf4"
    proc = isg_hil("trace", "stats", str(trace), "--json")
    assert proc.returncode == 0, proc.stderr
    assert '"BMS_Status"' in proc.stdout
    assert isg_hil("trace", "diff", str(tmp_path / "t.log"), str(trace)).returncode == 0


def test_an_mf4_trace_is_written_from_its_part_log_and_a_killed_writer_leaves_that_log(tmp_path):
    target = tmp_path / "live.mf4"
    writer = TraceWriter(target)
    writer.write(can.Message(timestamp=time.time(), arbitration_id=0x0C0, data=bytes(8), is_extended_id=False))
    assert (tmp_path / "live.mf4.part.log").exists() and not target.exists()
    writer.close()
    assert target.exists() and not (tmp_path / "live.mf4.part.log").exists()
    assert len(list(read_trace(target))) == 1
    script = ("import sys, time, can\nfrom isg_hil.bus.trace import TraceWriter\n"
              f"w = TraceWriter({str(tmp_path / 'killed.mf4')!r}, flush_every_s=0.01)\n"
              "print('writing', flush=True)\n"
              "while True:\n    w.write(can.Message(timestamp=time.time(), arbitration_id=0x0C0, data=bytes(8),"
              " is_extended_id=False))\n    w.maybe_flush()\n    time.sleep(0.001)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    part = tmp_path / "killed.mf4.part.log"
    kept = list(read_trace(part, warn=lambda _: None))
    assert len(kept) > 100
    assert convert_trace(part, tmp_path / "killed.mf4") == len(kept)


@pytest.mark.bus
def test_a_run_writes_timeseries_mf4_with_physical_signals_and_units(tmp_path):
    from asammdf import MDF

    out = tmp_path / "run"
    proc = isg_hil("run", "--cycle", "nedc", "--from", "0", "--to", "20", "--time-scale", "5", "--out", str(out),
                   "--no-ui", "--mf4", "--hcu-wait", "180")     # a first run compiles the HCU (numba cache)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with MDF(out / "timeseries.mf4") as mdf:
        v = mdf.get("v_kmh")
        assert v.unit == "km/h" and v.samples.max() > 10.0
        soc = mdf.get("Soc")                                        # decoded from BMS_Status, the DBC's unit
        assert soc.unit == "%" and 50.0 < soc.samples.mean() < 70.0
        assert mdf.get("EngineSpeed").unit == "rpm"
        speed = mdf.get("VehicleSpeed")                              # the bus over simulated time, as the plant
        assert speed.unit == "km/h" and -1.0 < speed.timestamps[speed.samples > 1.0][0] - v.timestamps[v.samples > 1.0][0] < 1.0
    assert len(list(read_trace(out / "trace.mf4"))) == len(list(read_trace(out / "trace.log")))


def test_without_asammdf_an_mf4_trace_is_a_one_line_error(tmp_path, monkeypatch):
    def missing():
        raise mf4.Mf4Unavailable(mf4.MISSING)

    monkeypatch.setattr(mf4, "require", missing)
    with pytest.raises(TraceError, match=r"install the mf4 extra \(pip install 'isg-hil\[mf4\]'\)"):
        TraceWriter(tmp_path / "t.mf4")
    existing = tmp_path / "x.mf4"
    existing.write_bytes(b"MDF     4.10    ")
    with pytest.raises(TraceError, match="mf4 extra"):
        list(decode_frames(existing, CONTRACT))



def test_the_cli_without_asammdf_says_which_extra_in_one_line(tmp_path):
    trace = synthetic_trace(tmp_path / "t.log")
    hide = ("import sys, importlib.abc\n"
            "class Hide(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'asammdf': raise ImportError(name)\n"
            "sys.meta_path.insert(0, Hide())\n"
            "from isg_hil.cli import main\n"
            f"sys.exit(main(['trace', 'convert', {str(trace)!r}, {str(tmp_path / 't.mf4')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", hide], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == ["isg-hil: error: MF4 needs asammdf: install the mf4 extra "
                                                "(pip install 'isg-hil[mf4]')"], proc.stderr


def test_python_can_loads_without_asammdf_until_an_mf4_is_read(tmp_path):
    """Every `isg-hil` verb defers asammdf (`mf4.defer`): python-can loads without it, and the first
    MF4 read or written loads it, through python-can's own LogReader too."""
    trace = synthetic_trace(tmp_path / "t.log")
    convert_trace(trace, tmp_path / "t.mf4")
    code = ("import sys\nfrom isg_hil.bus import mf4\nmf4.defer()\nimport can, can.io.mf4\n"
            "print(can.io.mf4.asammdf is None, 'pandas' in sys.modules)\n"
            f"print(mf4.available(), can.io.mf4.asammdf is not None, len(list(can.LogReader({str(tmp_path / 't.mf4')!r}))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["True", "False", "True", "True", str(len(list(read_trace(trace))))], proc.stderr
    already = "import can\nfrom isg_hil.bus import mf4\nmf4.defer()\nprint(mf4.available(), mf4._deferred)"
    proc = subprocess.run([sys.executable, "-c", already], capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["True", "False"], proc.stderr          # python-can loaded first: nothing changes


def test_the_harness_bench_process_imports_its_entry_point_before_python_can():
    """The harness's bench process (multiprocessing spawn) imports `isg_hil.testing.bench` and the
    scenario it is given before `_bench_main` runs, which leaves MF4 out: neither may import
    python-can (nor cantools, which imports it), or the bench would load asammdf at every start."""
    code = ("import sys\nimport isg_hil.testing.bench, isg_hil.testing.scenarios\n"
            "print(sorted(m for m in ('can', 'cantools', 'asammdf') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr
