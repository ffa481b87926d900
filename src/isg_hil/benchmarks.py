"""`isg-hil benchmark`: measured figures, each next to a baseline measured in the same run.

| key | what | baseline |
|---|---|---|
| offline_realtime_factor | simulated s per wall s, whole NEDC closed loop, dt = 1 ms, one core, the model compiled by numba | the same code as plain Python: a child process with numba's `NUMBA_DISABLE_JIT=1` (`simulate --python`) |
| sweep_vehicle_seconds_per_s, sweep_n | `isg_hil.sweep` of N = 1000 initial-SoC points, controllers and plant at 10 ms, one core, compiled | the same sweep as plain Python (a child process with `NUMBA_DISABLE_JIT=1`), 4 points |
| rt_jitter_us_p99, rt_deadline_misses | lateness of a 1 ms DeadlineClock loop (sleep then spin) | rt_naive_jitter_us_p99: `time.sleep(dt)` |
| bus_frames_per_s | encode+send and receive+decode through the embedded bus | raw send+receive without the codec |
| socketcand_frames_per_s, socketcand_send_frames_per_s | raw frames from a native client to python-can's socketcand client through the relay's socketcand endpoint, and back | bus_raw_frames_per_s: the same native to native |
| socketcand_latency_us_p50/p99 | one frame every 0.5 ms, sender's time.time() to the socketcand client's recv | embedded_latency_us_p50/p99: the same to a native client |
| hcu_roundtrip_us_p50/p99 | a status frame out -> our HCU's next command frame back, embedded bus, 1x | - (it includes the phase of the HCU's own 10 ms cycle; bus_latency_us_* is the one-way frame latency) |
| codec_encode_us, codec_decode_us | per frame, all 14 messages; ours clamps, counts and computes the E2E CRC, and checks length, CRC, counter and range (each side's frames as the bench does it: the status messages in one packing call or one `Supervision.receive`, the commands in another) | cantools strict encode (no CRC) / plain decode (no checks) |
| bench_{1x,10x,1x_spin}_cpu_{plant,hcu,relay} | CPU s per simulated s of each process of `isg-hil run` (NEDC from 0 s, embedded bus), from their own CPU times | bench_*_cpu_model: the compiled model's own calls in the same run (the floor) |
| bench_*_period_error_ms_p99 | the worst status message's p99 of abs(period - GenMsgCycleTime) as its frames left | - |
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np


def _percentiles(values_s, scale=1e6):
    a = np.asarray(values_s) * scale
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


_OFFLINE = """
import json, sys
from isg_hil import config, jit, sim
from isg_hil.cycles import load_cycle
cal = config.load_calibration()
sim.run(load_cycle("nedc", 0.01, 1, 0.0, 2.0), cal, sim.RunOptions())      # compile (or load) first
cycle = load_cycle("nedc", 0.01, 1, None, None)
best = max(cycle.duration_s / sim.run(cycle, cal, sim.RunOptions()).wall_s for _ in range(int(sys.argv[1])))
print(json.dumps({"loop": jit.LOOP, "factor": best}))
"""

_SWEEP = """
import json, sys, time
import numpy as np
from isg_hil import jit
from isg_hil.sweeps import sweep
n, t_to = int(sys.argv[1]), float(sys.argv[2])
points = [{"soc": float(x), "dt": 0.01} for x in np.linspace(0.45, 0.65, n)]
sweep(points[:2], "nedc", 1, 0.0, t_to)                                    # compile (or load) first
started = time.perf_counter()
sweep(points, "nedc", 1, 0.0, t_to)
print(json.dumps({"loop": jit.LOOP, "rate": n * t_to / (time.perf_counter() - started)}))
"""


def _measure(script: str, python: bool, *args) -> dict:
    """Run `script` in a child process, the model compiled or (`python`) as plain Python."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if python else "0"}
    done = subprocess.run([sys.executable, "-c", script, *map(str, args)], env=env, capture_output=True, text=True,
                          check=True)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    if figures["loop"] != ("python" if python else "compiled"):
        raise RuntimeError(f"the benchmark meant to run the {'python' if python else 'compiled'} model ran "
                           f"the {figures['loop']} one")
    return figures


def bench_offline(repeats: int) -> dict:
    ours = _measure(_OFFLINE, False, 5)["factor"]
    baseline = _measure(_OFFLINE, True, repeats)["factor"]
    return {"offline_realtime_factor": ours, "offline_baseline_realtime_factor": baseline,
            "offline_note": (f"whole NEDC, dt = 1 ms, best of 5 (baseline of {repeats}): the model compiled by numba "
                             "vs the same code as plain Python (NUMBA_DISABLE_JIT=1)")}


def bench_sweep(n: int, t_to: float | None, baseline_n: int = 4) -> dict:
    seconds = t_to or 1180.0
    return {"sweep_vehicle_seconds_per_s": _measure(_SWEEP, False, n, seconds)["rate"], "sweep_n": n,
            "sweep_baseline_vehicle_seconds_per_s": _measure(_SWEEP, True, baseline_n, seconds)["rate"],
            "sweep_note": (f"isg_hil.sweep of {n} initial-SoC points, NEDC 0-{seconds:g} s, controllers and plant at "
                           f"10 ms, one core, compiled vs the same code as plain Python ({baseline_n} points)")}


def bench_realtime(seconds: float, period_s: float = 0.001) -> dict:
    from isg_hil.realtime.loop import EventClock, try_realtime_priority

    features = try_realtime_priority()
    steps = int(seconds / period_s)
    clock = EventClock(period_s, capacity=steps + 1)
    clock.features = features
    clock.start()
    for n in range(steps):
        clock.wait_for(n)
    ours = clock.stats()
    # the naive loop: sleep one period after the previous step; its lateness is each step's start
    # against one period after the previous one (its drift is not even counted)
    starts = []
    t_prev = time.perf_counter()
    for _ in range(steps):
        time.sleep(period_s)
        now = time.perf_counter()
        starts.append(now - t_prev - period_s)
        t_prev = now
    _, naive_p99, _ = _percentiles(starts)
    return {"rt_jitter_us_p99": ours.jitter_us_p99, "rt_jitter_us_p50": ours.jitter_us_p50,
            "rt_jitter_us_max": ours.jitter_us_max, "rt_deadline_misses": ours.deadline_misses,
            "rt_naive_jitter_us_p99": naive_p99, "rt_steps": steps, "rt_period_us": period_s * 1e6,
            "rt_features": ours.realtime_features}


def bench_bus(frames: int) -> dict:
    import can

    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.embedded import start_embedded_bus
    from isg_hil.signals import HcuCommands, VehicleStatus

    contract = BusContract()
    codecs = contract.status + contract.commands
    sources = [VehicleStatus() if c.sender != "HCU" else HcuCommands() for c in codecs]
    with start_embedded_bus(0) as server:
        tx, rx = can.Bus(**server.config), can.Bus(**server.config)
        try:
            time.sleep(0.2)

            def run(with_codec: bool) -> float:
                started = time.perf_counter()
                for i in range(frames):
                    k = i % len(codecs)
                    payload = codecs[k].encode(sources[k], i) if with_codec else b"\0" * 8
                    tx.send(can.Message(arbitration_id=codecs[k].frame_id, data=payload, is_extended_id=False))
                got = 0
                target = contract.status_defaults(), contract.command_defaults()
                while got < frames:
                    msg = rx.recv(2.0)
                    if msg is None:
                        raise RuntimeError(f"embedded bus lost frames: {got} of {frames}")
                    if with_codec:
                        codec = contract.by_id[msg.arbitration_id]
                        codec.decode_into(bytes(msg.data), target[1] if codec.sender == "HCU" else target[0])
                    got += 1
                return frames / (time.perf_counter() - started)

            raw = run(False)
            ours = run(True)
        finally:
            tx.shutdown()
            rx.shutdown()
    return {"bus_frames_per_s": ours, "bus_raw_frames_per_s": raw}


def bench_socketcand(frames: int, latency_frames: int) -> dict:
    import logging

    import can

    from isg_hil.bus.embedded import start_embedded_bus
    from isg_hil.bus.relay import RelayServer

    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)   # per straddled read

    def throughput(tx, rx) -> float:
        started = time.perf_counter()
        for i in range(frames):
            tx.send(can.Message(arbitration_id=0x100 + i % 64, data=i.to_bytes(8, "little"), is_extended_id=False))
        for got in range(frames):
            msg = rx.recv(5.0)
            if msg is None:
                raise RuntimeError(f"socketcand endpoint lost frames: {got} of {frames}")
        return frames / (time.perf_counter() - started)

    def latency(tx, rx) -> list[float]:
        out = []
        for i in range(latency_frames):
            tx.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
            msg = rx.recv(1.0)
            if msg is None:
                raise RuntimeError("socketcand endpoint lost a frame")
            out.append(time.time() - msg.timestamp)
            time.sleep(0.0005)
        return out

    with start_embedded_bus(0) as server:
        native = can.Bus(**server.config)
        sc = can.Bus(interface="socketcand", channel="vcan0", host="127.0.0.1", port=server.socketcand_port,
                     tcp_tune=True)
        other = None
        try:
            time.sleep(2 * RelayServer.JOIN_HOLD_S)
            to_sc = throughput(native, sc)
            from_sc = throughput(sc, native)
            l_sc = _percentiles(latency(native, sc))
            other = can.Bus(**server.config)                # joined now: no backlog of the bursts above
            time.sleep(0.1)
            l_native = _percentiles(latency(native, other))
        finally:
            for bus in (native, other, sc):
                if bus is not None:
                    bus.shutdown()
    return {"socketcand_frames_per_s": to_sc, "socketcand_send_frames_per_s": from_sc,
            "socketcand_latency_us_p50": l_sc[0], "socketcand_latency_us_p99": l_sc[1],
            "embedded_latency_us_p50": l_native[0], "embedded_latency_us_p99": l_native[1]}


def bench_roundtrip(seconds: float) -> dict:
    import can

    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.embedded import start_embedded_bus
    from isg_hil.shell.run import HcuProcess, our_hcu_command

    contract = BusContract()
    status = contract.status_defaults()
    command_ids = {c.frame_id for c in contract.commands}
    first_command = contract.commands[0].frame_id       # the first frame of each HCU cycle's burst
    trip, latency = [], []
    with start_embedded_bus(0) as server:
        bus = can.Bus(**server.config)
        log = Path(".bench-hcu.log")
        hcu = HcuProcess(our_hcu_command("torquesplit", "reg3", 1.0, None, None), server.environment(), log)
        try:
            k, sent_at = 0, None
            start = time.perf_counter()
            # measured from 1 s after the HCU's first command (it loads its compiled model first)
            answering, end = None, time.monotonic() + 60.0
            while time.monotonic() < end:
                due = start + k * 0.01
                while (left := due - time.perf_counter()) > 0:      # receive until the next send is due
                    msg = bus.recv(left)
                    if msg is None or msg.arbitration_id not in command_ids:
                        continue
                    if answering is None:
                        answering = time.monotonic()
                        end = answering + 1.0 + seconds
                    if time.monotonic() < answering + 1.0:
                        continue
                    latency.append(time.time() - msg.timestamp)
                    if sent_at is not None and msg.arbitration_id == first_command:
                        trip.append(time.perf_counter() - sent_at)
                        sent_at = None
                for codec in contract.status:
                    if k % int(round(codec.cycle_s / 0.01)) == 0:
                        bus.send(can.Message(arbitration_id=codec.frame_id, data=codec.encode(status, k),
                                             is_extended_id=False))
                if sent_at is None:
                    sent_at = time.perf_counter()
                k += 1
        finally:
            hcu.stop()
            bus.shutdown()
            log.unlink(missing_ok=True)
    if not trip:
        raise RuntimeError("the HCU never answered")
    p50, p99, _ = _percentiles(trip)
    l50, l99, _ = _percentiles(latency)
    return {"hcu_roundtrip_us_p50": p50, "hcu_roundtrip_us_p99": p99, "hcu_roundtrip_samples": len(trip),
            "bus_latency_us_p50": l50, "bus_latency_us_p99": l99}


def bench_codec(repeats: int) -> dict:
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.e2e import COUNTER_MODULO
    from isg_hil.bus.packing import FramePacker
    from isg_hil.bus.supervision import Supervision
    from isg_hil.bus.wire import RECORD
    from isg_hil.signals import HcuCommands, VehicleStatus

    contract = BusContract()
    codecs = contract.status + contract.commands
    sources = [VehicleStatus() if c.sender != "HCU" else HcuCommands() for c in codecs]
    payloads = [c.encode(s, 1) for c, s in zip(codecs, sources)]

    def per_frame(fn) -> float:
        best = []
        for _ in range(5):
            started = time.perf_counter()
            for _ in range(repeats):
                for i in range(len(codecs)):
                    fn(i)
            best.append((time.perf_counter() - started) / (repeats * len(codecs)))
        return min(best) * 1e6

    # encoded as the plant and the HCU encode them: each side's messages in one packing call
    groups = [(FramePacker(contract.status), VehicleStatus(), list(range(len(contract.status)))),
              (FramePacker(contract.commands), HcuCommands(), list(range(len(contract.commands))))]

    def per_frame_packed() -> float:
        best = []
        for _ in range(5):
            started = time.perf_counter()
            for _ in range(repeats):
                for packer, source, chosen in groups:
                    packer.encode(source, chosen, [3] * len(chosen))
            best.append((time.perf_counter() - started) / (repeats * len(codecs)))
        return min(best) * 1e6

    # checked (length, CRC, counter, range) and decoded as the plant and the HCU receive them: each
    # side's frames in one call, with the counters moving on so that every frame is fresh and decoded
    receivers = []
    for group, source in ((contract.status, VehicleStatus()), (contract.commands, HcuCommands())):
        batches = [b"".join(RECORD.pack(0.0, c.frame_id, 0, c.length, c.encode(source, n)) for c in group)
                   for n in range(COUNTER_MODULO)]
        receivers.append((Supervision(group), batches))

    def per_frame_received() -> float:
        best = []
        for _ in range(5):
            started = time.perf_counter()
            for r in range(repeats):
                for supervision, batches in receivers:
                    supervision.receive(batches[r % COUNTER_MODULO])
            best.append((time.perf_counter() - started) / (repeats * len(codecs)))
        return min(best) * 1e6

    raw = [c.message.decode(p, decode_choices=False) for c, p in zip(codecs, payloads)]
    return {
        "codec_encode_us": per_frame_packed(),
        "codec_decode_us": per_frame_received(),
        "codec_baseline_strict_encode_us": per_frame(lambda i: codecs[i].message.encode(raw[i], strict=True)),
        "codec_baseline_decode_us": per_frame(lambda i: codecs[i].message.decode(payloads[i])),
    }


def bench_hcu_cycle(cycles: int) -> dict:
    """Our HCU process's cycle (`HcuNode.step` with its DTC monitors and UDS server) in this process,
    each cycle's status frames handed in by a stub of the embedded bus that returns them as its
    records (`drain_records`) and swallows the four commands (`send_records`), as the bus run's HCU
    reads and writes them: CPU per cycle, with the CPU caches warm (the bus run's figures pay a cold
    start at every wake). Baseline: the strategy's own step inside it (`loop.hcu_cycle`, the compiled `hcu_step`).
    Then the same cycle after a 10 ms sleep each, as a bus run's HCU wakes (median CPU per cycle),
    against a compiled call that does nothing (the supervision ticking no message) after the same
    sleep: the cost of waking at all."""
    import collections

    import can

    from isg_hil import config, loop, sim
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.supervision import tick_messages
    from isg_hil.bus.wire import RECORD
    from isg_hil.diag.ecu import DiagnosticServer
    from isg_hil.options import RunOptions
    from isg_hil.shell.hcu import HcuNode

    class StubBus(can.BusABC):
        def __init__(self):
            self.frames: collections.deque = collections.deque()      # the records of each cycle to come
            self.channel_info = "stub"
            super().__init__(channel="stub")

        def drain_records(self) -> bytes:
            return self.frames.popleft() if self.frames else b""

        def send_records(self, records) -> None:
            pass

        def _recv_internal(self, timeout):
            return None, True

        def send(self, msg, timeout=None):
            pass

    cal, contract, opts = config.load_calibration(), BusContract(), RunOptions(variant="torquesplit")
    bus = StubBus()
    node = HcuNode(bus, contract, sim.Hcu(cal, opts), opts.cycle_s)
    node.diag = DiagnosticServer(contract, config.load_table(None, "hcu", "diagnostics", config.HcuDiagnostics),
                                 None, node.send_diagnostic, cal.hcu.strategy)
    status = contract.status_defaults()
    every = {c.frame_id: round(c.cycle_s / opts.cycle_s) for c in contract.status}
    frames = [b"".join(RECORD.pack(0.0, c.frame_id, 0, len(data), data) for c in contract.status
                       if n % every[c.frame_id] == 0 for data in [bytes(c.encode(status, n // every[c.frame_id]))])
              for n in range(cycles)]
    warm = cycles // 10
    for n in range(warm):
        bus.frames.append(frames[n])
        node.step()
    started = time.process_time()
    for n in range(warm, cycles):
        bus.frames.append(frames[n])
        node.step()
    cycle_s = time.process_time() - started
    # the strategy alone: the compiled `hcu_cycle` the node's cycle calls, on the node's records
    params, hcu = node.strategy.core
    started = time.process_time()
    for n in range(warm, cycles):
        loop.hcu_cycle(params, hcu, node.status_record, node.command_record)
    strategy_s = time.process_time() - started

    def after_sleep(call, repeats: int) -> float:
        spent = []
        for n in range(repeats):
            time.sleep(0.01)
            started = time.thread_time()
            call(n)
            spent.append(time.thread_time() - started)
        return 1e6 * float(np.median(spent))

    def step(n):
        bus.frames.append(frames[warm + n % measured])
        node.step()

    measured = cycles - warm
    sup = node.supervision
    asleep_repeats = min(300, measured)
    woken_us = after_sleep(step, asleep_repeats)
    floor_us = after_sleep(lambda n: tick_messages(sup.counts, sup.times, 0.0, 0, 0, sup.valid), asleep_repeats)
    bus.shutdown()
    return {"hcu_cycle_us": 1e6 * cycle_s / measured, "hcu_strategy_step_us": 1e6 * strategy_s / measured,
            "hcu_cycle_after_sleep_us": woken_us, "compiled_call_after_sleep_us": floor_us}


def bench_bench(seconds_1x: float, seconds_10x: float) -> dict:
    """`isg-hil run` at 1x, at 10x, at 1x with a 100 us spin before each deadline, and at 1x with the
    status frames sent at ten phases of the cycle (0, 1, ..., 9 ms: the baseline, one wake per plant
    step but one) instead of the DBC's: CPU per simulated second of plant, HCU and relay, the model's
    own share, and how the bench kept time."""
    import os
    import subprocess
    import sys
    import tempfile

    from isg_hil.bus.codec import BusContract, dbc_with_send_offsets, default_dbc

    contract = BusContract(None)
    ten_phases = dbc_with_send_offsets(default_dbc().read_text(),
                                       {c.frame_id: i % 10 for i, c in enumerate(contract.status)})
    figures = {}
    for name, scale, seconds, spin_us, dbc in (("1x", 1.0, seconds_1x, 0, None), ("10x", 10.0, seconds_10x, 0, None),
                                               ("1x_spin", 1.0, seconds_1x, 100, None),
                                               ("1x_ten_phases", 1.0, seconds_1x, 0, ten_phases)):
        with tempfile.TemporaryDirectory() as tmp:
            command = [sys.executable, "-m", "isg_hil.cli", "run", "--no-ui", "--cycle", "nedc", "--to", repr(seconds),
                       "--time-scale", repr(scale), "--out", tmp]
            if dbc is not None:
                (Path(tmp) / "ten_phases.dbc").write_text(dbc)
                command += ["--dbc", str(Path(tmp) / "ten_phases.dbc")]
            subprocess.run(command, env={**os.environ, "ISG_HIL_SPIN_US": str(spin_us)}, capture_output=True,
                           text=True, check=True)
            bus = json.loads((Path(tmp) / "summary.json").read_text())["bus"]
        for who, value in bus["cpu_per_sim_s"].items():
            figures[f"bench_{name}_cpu_{who}"] = value
        loop = bus["loop"]
        figures[f"bench_{name}_missed_pct"] = 100.0 * loop["deadline_misses"] / max(1, loop["events"])
        figures[f"bench_{name}_timeouts"] = bus["timeouts"]
        figures[f"bench_{name}_period_error_ms_p99"] = max(m["p99"] for m in bus["status_period_error_ms"].values())
        figures[f"bench_{name}_wakes_per_sim_s"] = loop["events"] / seconds
    figures["bench_note"] = (f"isg-hil run, NEDC 0-{seconds_1x:g} s at 1x and 0-{seconds_10x:g} s at 10x, our HCU, "
                             "embedded bus; ten_phases: the status frames at 0..9 ms of the cycle")
    return figures


def bench_diag(seconds: float, poll_hz: float = 10.0) -> dict:
    """`isg-hil run` at 1x twice, the second time with a UDS tester reading three DIDs (0x22 F190,
    0100, 0104) at `poll_hz`: the HCU's command period (wall time, from the trace's send stamps of
    HCU_McuCommand) with and without the tester, and the tester's response times."""
    import os
    import socket
    import subprocess
    import sys
    import tempfile
    import threading

    import numpy as np

    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.selection import open_bus
    from isg_hil.bus.trace import read_trace
    from isg_hil.diag import dids
    from isg_hil.diag.tester import UdsTester

    contract = BusContract()
    mcu = contract.by_name["HCU_McuCommand"].frame_id
    figures = {}
    for name, polled in (("alone", False), ("polled", True)):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        env = {**os.environ, "ISG_HIL_EMBEDDED_PORT": str(port), "ISG_HIL_SOCKETCAND_PORT": "0"}
        with tempfile.TemporaryDirectory() as tmp:
            command = [sys.executable, "-m", "isg_hil.cli", "run", "--no-ui", "--cycle", "nedc", "--to", repr(seconds),
                       "--time-scale", "1", "--out", tmp]
            env["ISG_HIL_HCU_MEMORY"] = str(Path(tmp) / "hcu-fault-memory.json")
            proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            answers: list[float] = []
            done = threading.Event()

            def poll() -> None:
                deadline = time.monotonic() + 60.0
                while not done.is_set():
                    try:
                        bus = open_bus({"interface": "embedded", "channel": f"127.0.0.1:{port}"})
                        break
                    except Exception:  # the bench is not up yet
                        if time.monotonic() > deadline:
                            return
                        time.sleep(0.2)
                with UdsTester(bus, contract.diagnostics) as tester:
                    next_t = time.monotonic()
                    while not done.is_set():
                        start = time.perf_counter()
                        try:
                            tester.read(dids.VIN, dids.SOC, dids.DEGRADED)
                            answers.append(time.perf_counter() - start)
                        except Exception:  # the HCU not up yet, or gone at the end
                            pass
                        next_t += 1.0 / poll_hz
                        done.wait(max(0.0, next_t - time.monotonic()))
                bus.shutdown()

            thread = threading.Thread(target=poll, daemon=True) if polled else None
            if thread:
                thread.start()
            proc.wait()
            done.set()
            if thread:
                thread.join(10)
            stamps = np.array([m.timestamp for m in read_trace(Path(tmp) / "trace.log") if m.arbitration_id == mcu])
        periods_ms = np.diff(stamps) * 1e3
        figures[f"diag_{name}_period_ms_p50"] = float(np.percentile(periods_ms, 50))
        figures[f"diag_{name}_period_ms_p99"] = float(np.percentile(periods_ms, 99))
        figures[f"diag_{name}_period_ms_max"] = float(periods_ms.max())
        if polled:
            figures["diag_answers"] = len(answers)
            figures["diag_answer_ms_p50"] = float(np.percentile(answers, 50) * 1e3) if answers else float("nan")
            figures["diag_answer_ms_p99"] = float(np.percentile(answers, 99) * 1e3) if answers else float("nan")
    figures["diag_note"] = (f"isg-hil run, NEDC 0-{seconds:g} s at 1x, our HCU; the tester reads 3 DIDs at "
                            f"{poll_hz:g} Hz ({figures.get('diag_answers', 0)} answers)")
    return figures


def bench_fmu(steps: int, bus_seconds: float, bus_scale: float = 3.0) -> dict:
    """One 1 ms plant step through the exported FMU (FMPy's FMU2Slave: set 7 inputs, doStep, get 16
    outputs) against the same step of the native plant behind the same boundary (`PlantModel`)."""
    import tempfile

    import fmpy
    from fmpy.fmi2 import FMU2Slave

    from isg_hil import config
    from isg_hil.fmu.export import export
    from isg_hil.fmu.plant_model import PlantModel
    from isg_hil.plant.boundary import INPUTS, OUTPUTS

    model = PlantModel(config.load_calibration())
    values = {"engine_combustion_torque": 60.0, "engine_fuel_per_joule": 2.2e-7, "gear": 1, "clutch_capacity": 200.0}

    def native_step():
        for name, value in values.items():
            model.set(name, value)
        model.step(0.001)
        return [model.get(p.name) for p in OUTPUTS]

    native_step()
    start = time.perf_counter()
    for _ in range(steps):
        native_step()
    native_us = (time.perf_counter() - start) / steps * 1e6
    with tempfile.TemporaryDirectory() as tmp:
        path = str(export(Path(tmp) / "plant.fmu"))
        md = fmpy.read_model_description(path)
        refs = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(path, unzipdir=str(Path(tmp) / "x")),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        reals = [p.name for p in INPUTS if p.kind == "Real" and p.name in values]
        real_in = [refs[n] for n in reals]
        real_out = [refs[p.name] for p in OUTPUTS if p.kind == "Real"]
        bool_out = [refs[p.name] for p in OUTPUTS if p.kind == "Boolean"]
        fmu.setInteger([refs["gear"]], [1])
        t = 0.0
        start = time.perf_counter()
        for _ in range(steps):
            fmu.setReal(real_in, [values[n] for n in reals])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.001)
            fmu.getReal(real_out)
            fmu.getBoolean(bool_out)
            t += 0.001
        fmu_us = (time.perf_counter() - start) / steps * 1e6
        fmu.terminate()
        fmu.freeInstance()
    figures = {"fmu_step_us": fmu_us, "fmu_native_step_us": native_us}
    figures.update(_bench_with_fmu_plant(bus_seconds, bus_scale))
    figures["fmu_note"] = (f"one 1 ms plant step with inputs and outputs, {steps} steps; the bench with each plant: "
                           f"isg-hil run NEDC 0-{bus_seconds:g} s at {bus_scale:g}x, our HCU")
    return figures


def _bench_with_fmu_plant(seconds: float, scale: float) -> dict:
    """`isg-hil run` with our plant native and exported as an FMU (`--plant-fmu`): plant CPU per
    simulated second, wakes a plant step or more late, peer timeouts."""
    import os
    import subprocess
    import sys
    import tempfile

    from isg_hil.fmu.export import export, map_path_of

    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export(Path(tmp) / "plant.fmu")
        for name, extra in (("native", []), ("fmu", ["--plant-fmu", str(fmu), "--fmu-map", str(map_path_of(fmu))])):
            out = Path(tmp) / name
            subprocess.run([sys.executable, "-m", "isg_hil.cli", "run", "--no-ui", "--to", repr(seconds), "--time-scale",
                            repr(scale), "--out", str(out), *extra], env={**os.environ, "ISG_HIL_HCU_MEMORY":
                                                                        str(Path(tmp) / "memory.json")},
                           capture_output=True, text=True, check=True)
            bus = json.loads((out / "summary.json").read_text())["bus"]
            figures[f"fmu_bus_{name}_cpu_plant"] = bus["cpu_per_sim_s"]["plant"]
            figures[f"fmu_bus_{name}_missed_pct"] = 100.0 * bus["loop"]["deadline_misses"] / max(1, bus["loop"]["events"])
            figures[f"fmu_bus_{name}_timeouts"] = bus["timeouts"]
    return figures


GROUPS = ("codec", "bus", "socketcand", "realtime", "roundtrip", "offline", "sweep", "bench", "diag", "fmu")


def run_all(quick: bool, only: str | None = None) -> dict:
    figures = {"machine": f"{platform.node()} {platform.machine()} {platform.python_version()}",
               "quick": quick, "date": time.strftime("%Y-%m-%d %H:%M")}
    wanted = set(GROUPS) if only is None else {only}
    if "codec" in wanted:
        figures.update(bench_codec(200 if quick else 2000))
        figures.update(bench_hcu_cycle(3000 if quick else 30000))
    if "bus" in wanted:
        figures.update(bench_bus(20_000 if quick else 100_000))
    if "socketcand" in wanted:
        figures.update(bench_socketcand(20_000 if quick else 100_000, 1000 if quick else 5000))
    if "realtime" in wanted:
        figures.update(bench_realtime(5.0 if quick else 60.0))
        half = bench_realtime(2.0 if quick else 60.0, 0.0005)
        figures.update({f"rt_500us_{k[3:]}": v for k, v in half.items() if k.startswith("rt_") and k != "rt_features"})
    if "roundtrip" in wanted:
        figures.update(bench_roundtrip(5.0 if quick else 30.0))
    if "offline" in wanted:
        figures.update(bench_offline(1 if quick else 3))
    if "sweep" in wanted:
        figures.update(bench_sweep(1000, 195.0 if quick else None))
    if "bench" in wanted:
        figures.update(bench_bench(30.0 if quick else 120.0, 30.0 if quick else 400.0))
    if "diag" in wanted:
        figures.update(bench_diag(15.0 if quick else 60.0))
    if "fmu" in wanted:
        figures.update(bench_fmu(2000 if quick else 20000, 20.0 if quick else 120.0))
    return figures


ROWS = [
    ("offline closed loop, realtime factor", "offline_realtime_factor", "offline_baseline_realtime_factor", "x"),
    ("sweep, vehicle s per wall s", "sweep_vehicle_seconds_per_s", "sweep_baseline_vehicle_seconds_per_s", ""),
    ("loop lateness p99 (1 ms)", "rt_jitter_us_p99", "rt_naive_jitter_us_p99", "us"),
    ("bus frames/s (codec + embedded bus)", "bus_frames_per_s", "bus_raw_frames_per_s", ""),
    ("socketcand endpoint: frames/s to a python-can client", "socketcand_frames_per_s", "bus_raw_frames_per_s", ""),
    ("socketcand endpoint: frames/s from a python-can client", "socketcand_send_frames_per_s", "bus_raw_frames_per_s", ""),
    ("socketcand endpoint: one-way latency p50", "socketcand_latency_us_p50", "embedded_latency_us_p50", "us"),
    ("socketcand endpoint: one-way latency p99", "socketcand_latency_us_p99", "embedded_latency_us_p99", "us"),
    ("HCU round trip p50", "hcu_roundtrip_us_p50", None, "us"),
    ("HCU round trip p99", "hcu_roundtrip_us_p99", None, "us"),
    ("HCU frame latency on the bus p50", "bus_latency_us_p50", None, "us"),
    ("HCU frame latency on the bus p99", "bus_latency_us_p99", None, "us"),
    ("encode per frame", "codec_encode_us", "codec_baseline_strict_encode_us", "us"),
    ("decode per frame", "codec_decode_us", "codec_baseline_decode_us", "us"),
    ("HCU cycle in process (frames in, DTC monitors, 4 frames out)", "hcu_cycle_us", "hcu_strategy_step_us", "us"),
    ("HCU cycle in process after a 10 ms sleep (CPU, median)", "hcu_cycle_after_sleep_us",
     "compiled_call_after_sleep_us", "us"),
    ("bench at 1x: plant CPU s per simulated s", "bench_1x_cpu_plant", "bench_1x_cpu_model", ""),
    ("bench at 1x: HCU CPU s per simulated s", "bench_1x_cpu_hcu", "bench_1x_cpu_model", ""),
    ("bench at 1x: relay CPU s per simulated s", "bench_1x_cpu_relay", "bench_1x_cpu_model", ""),
    ("bench at 10x: plant CPU s per simulated s", "bench_10x_cpu_plant", "bench_10x_cpu_model", ""),
    ("bench at 10x: HCU CPU s per simulated s", "bench_10x_cpu_hcu", "bench_10x_cpu_model", ""),
    ("bench at 10x: relay CPU s per simulated s", "bench_10x_cpu_relay", "bench_10x_cpu_model", ""),
    ("bench at 1x, 100 us spin: plant CPU s per simulated s", "bench_1x_spin_cpu_plant", "bench_1x_cpu_plant", ""),
    ("bench at 1x, status at ten phases: plant CPU s per simulated s", "bench_1x_ten_phases_cpu_plant", "bench_1x_cpu_plant", ""),
    ("bench at 1x, status at ten phases: relay CPU s per simulated s", "bench_1x_ten_phases_cpu_relay", "bench_1x_cpu_relay", ""),
    ("plant wakes per simulated s at 1x", "bench_1x_wakes_per_sim_s", None, ""),
    ("plant wakes per simulated s at 1x, status at ten phases", "bench_1x_ten_phases_wakes_per_sim_s", "bench_1x_wakes_per_sim_s", ""),
    ("status period error p99 at 1x", "bench_1x_period_error_ms_p99", None, "ms"),
    ("status period error p99 at 1x, 100 us spin", "bench_1x_spin_period_error_ms_p99", "bench_1x_period_error_ms_p99", "ms"),
    ("status period error p99 at 10x", "bench_10x_period_error_ms_p99", None, "ms"),
    ("plant wakes late by a step or more at 10x", "bench_10x_missed_pct", None, "%"),
    ("HCU command period p50 at 1x, tester at 10 Hz", "diag_polled_period_ms_p50", "diag_alone_period_ms_p50", "ms"),
    ("HCU command period p99 at 1x, tester at 10 Hz", "diag_polled_period_ms_p99", "diag_alone_period_ms_p99", "ms"),
    ("HCU command period max at 1x, tester at 10 Hz", "diag_polled_period_ms_max", "diag_alone_period_ms_max", "ms"),
    ("UDS answer 0x22 (3 DIDs) p50 at 1x", "diag_answer_ms_p50", None, "ms"),
    ("UDS answer 0x22 (3 DIDs) p99 at 1x", "diag_answer_ms_p99", None, "ms"),
    ("plant step through the FMU (FMPy, 1 ms)", "fmu_step_us", "fmu_native_step_us", "us"),
    ("bench with the FMU plant: plant CPU s per simulated s", "fmu_bus_fmu_cpu_plant", "fmu_bus_native_cpu_plant", ""),
    ("bench with the FMU plant: wakes late by a step or more", "fmu_bus_fmu_missed_pct", "fmu_bus_native_missed_pct", "%"),
    ("bench with the FMU plant: peer timeouts", "fmu_bus_fmu_timeouts", "fmu_bus_native_timeouts", ""),
]


def _shown(value: float) -> str:
    return f"{value:,.1f}" if abs(value) >= 10 else f"{value:.3g}"


def shown_rows(figures: dict) -> list[tuple[str, str, str, str]]:
    """The rows of ROWS this run measured, as shown: figure, ours, baseline, ours / baseline."""
    rows = []
    for name, key, base, unit in ROWS:
        if key not in figures:
            continue
        ours, b = figures[key], figures.get(base) if base else None
        rows.append((name, f"{_shown(ours)} {unit}".strip(), "-" if b is None else f"{_shown(b)} {unit}".strip(),
                     "-" if not b else f"{ours / b:.2f}"))
    return rows


def print_table(figures: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"isg-hil benchmark ({'quick' if figures['quick'] else 'full'}) on {figures['machine']}")
    for col in ("figure", "ours", "baseline", "ours / baseline"):
        table.add_column(col, justify="left" if col == "figure" else "right")
    for row in shown_rows(figures):
        table.add_row(*row)
    Console().print(table)
    if "rt_500us_steps" not in figures or "sweep_n" not in figures:
        print("note: " + "; ".join(figures[k] for k in ("offline_note", "sweep_note", "bench_note", "diag_note",
                                                           "fmu_note")
                                   if k in figures))
        return
    print(f"0.5 ms step: lateness p99 {figures['rt_500us_jitter_us_p99']:.1f} us (time.sleep: "
          f"{figures['rt_500us_naive_jitter_us_p99']:.1f} us), {figures['rt_500us_deadline_misses']} misses "
          f"of {figures['rt_500us_steps']} steps")
    print(f"deadline misses: {figures['rt_deadline_misses']} of {figures['rt_steps']} steps; "
          f"in effect: {', '.join(figures['rt_features'])}; sweep N = {figures['sweep_n']}")
    print(f"note: {figures['offline_note']}; {figures['sweep_note']}; {figures['bench_note']}")


BEGIN, END = "<!-- isg-hil benchmark --markdown: begin -->", "<!-- isg-hil benchmark --markdown: end -->"
NOTES = ("offline_note", "sweep_note", "bench_note", "diag_note", "fmu_note")


def machine() -> str:
    """The machine, once: CPU model and count, memory, OS, Python."""
    import os

    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    memory = ""
    try:
        kib = int(next(line.split()[1] for line in Path("/proc/meminfo").read_text().splitlines()
                       if line.startswith("MemTotal")))
        memory = f", {kib / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    return (f"{os.cpu_count()} x {cpu}{memory}; {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}")


def markdown(figures: dict) -> str:
    """The generated part of BENCHMARKS.md: the machine, the table of ratios, what each group ran."""
    lines = [BEGIN, "", f"Machine: {machine()}. Run: `isg-hil benchmark{' --quick' if figures['quick'] else ''}`"
             f"{'' if not figures.get('only') else ' --only ' + figures['only']}.", "",
             "| figure | ours | baseline | ours / baseline |", "|---|---:|---:|---:|"]
    lines += [f"| {' | '.join(row)} |" for row in shown_rows(figures)]
    lines += ["", *(f"- {figures[k]}" for k in NOTES if k in figures), "", END]
    return "\n".join(lines) + "\n"


def write_markdown(path: Path, figures: dict) -> None:
    """Put the generated part into `path` between its markers (the rest of the file is kept), or
    write a file that is only that part."""
    text = path.read_text() if path.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + markdown(figures) + rest.split(END, 1)[1].lstrip("\n")
    else:
        text = markdown(figures)
    path.write_text(text)


def main(args) -> int:
    figures = run_all(args.quick, getattr(args, "only", None))
    figures["only"] = getattr(args, "only", None)
    print_table(figures)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    if getattr(args, "markdown", None):
        write_markdown(args.markdown, figures)
    return 0
