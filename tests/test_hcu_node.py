"""The HCU process's cycle (`shell.hcu`): our compiled strategy runs inside the node's one compiled
cycle (`shell.hcu_cycle`), a strategy written in Python between its two halves; both must put the
same frames on the bus, through lost peers, corrupt frames and an ECU reset."""

import dataclasses
import time

import can
import numpy as np

from isg_hil import config, sim
from isg_hil.bus.codec import BusContract
from isg_hil.bus.wire import RECORD
from isg_hil.diag.ecu import DiagnosticServer
from isg_hil.diag.monitors import FAILED, NOT_RUN, peer_results
from isg_hil.shell.hcu import HcuNode
from isg_hil.signals import IsgMode, VehicleStatus

CONTRACT = BusContract()


class CycleWire(can.BusABC):
    """Hands the node one cycle's status records per `drain_records` and keeps what it sends."""

    def __init__(self, cycles):
        self.cycles, self.n, self.sent = cycles, 0, []
        super().__init__(channel="cycles")

    def drain_records(self):
        self.n += 1
        return self.cycles[self.n - 1] if self.n <= len(self.cycles) else b""

    def send_payloads(self, frames):
        self.sent.append(list(frames))

    def send(self, msg, timeout=None):
        self.sent.append([(msg.arbitration_id, bytes(msg.data))])

    def _recv_internal(self, timeout):
        return None, False


class RecordWire(CycleWire):
    """A bus that takes the embedded bus's records (`send_records`), as the HCU's frames go out
    on it: kept as (ID, payload) like `CycleWire`'s."""

    def send_records(self, records):
        frames = []
        for stamp, frame_id, flags, dlc, data in RECORD.iter_unpack(bytes(records)):
            assert stamp > 0 and flags == 0          # stamped when sent, data frames
            frames.append((frame_id, data[:dlc]))
        self.sent.append(frames)


class InPython:
    """Our strategy seen as a user's Python one: `step(VehicleStatus) -> HcuCommands` only."""

    def __init__(self, hcu):
        self.hcu = hcu

    def step(self, status):
        return self.hcu.step(status)

    def reset(self):
        self.hcu.reset()


def status_cycles(n: int) -> list[bytes]:
    """n HCU cycles of status frames: the car pulling away and braking, the BMS silent in cycles
    120-150 (the ISG planned out), an EMS frame with a bad CRC in cycle 200."""
    every = {c.frame_id: round(c.cycle_s / 0.01) for c in CONTRACT.status}
    sent = dict.fromkeys(every, 0)
    out = []
    for k in range(n):
        t = k * 0.01
        status = dataclasses.replace(CONTRACT.status_defaults(), accel_pedal=0.3 if t < 1.5 else 0.0,
                                     brake_pedal=0.2 if t >= 2.0 else 0.0, brake_switch=t >= 2.0,
                                     vehicle_speed=min(t, 1.5) * 4.0, engine_speed=150.0 + 40.0 * min(t, 1.5),
                                     gear_actual=1 if t > 0.2 else 0, soc=0.6 - 0.01 * t,
                                     engine_torque_max=120.0, isg_motor_limit=40.0, isg_generator_limit=40.0)
        records = b""
        for codec in CONTRACT.status:
            if k % every[codec.frame_id] or (codec.sender == "BMS" and 120 <= k < 150):
                continue
            payload = codec.encode(status, sent[codec.frame_id])
            sent[codec.frame_id] += 1
            if k == 200 and codec.sender == "EMS":
                payload = bytes([payload[0] ^ 0x55]) + payload[1:]
            records += RECORD.pack(t, codec.frame_id, 0, len(payload), payload)
        out.append(records)
    return out


def run_node(strategy, cycles, wire_type=CycleWire, diag=False, before_step=None):
    wire = wire_type(cycles)
    node = HcuNode(wire, CONTRACT, strategy, 0.01)
    if diag:
        settings = config.load_table(None, "hcu", "diagnostics", config.HcuDiagnostics)
        node.diag = DiagnosticServer(CONTRACT, settings, None, node.send_diagnostic)
    for k in range(len(cycles)):
        if k == 250:
            node.reset()                       # as an ECUReset does
        if before_step is not None:
            before_step(node)
        node.step()
    wire.shutdown()
    return node, wire.sent


def test_a_python_strategy_and_the_compiled_one_send_the_same_frames():
    cal = config.load_calibration()
    cycles = status_cycles(320)
    compiled, compiled_frames = run_node(sim.Hcu(cal, sim.RunOptions()), cycles)
    python, python_frames = run_node(InPython(sim.Hcu(cal, sim.RunOptions())), cycles)
    as_records, records_frames = run_node(sim.Hcu(cal, sim.RunOptions()), cycles, RecordWire)
    assert len(compiled_frames) > 250 and compiled_frames == python_frames == records_frames
    assert compiled.isg_inhibited_cycles == python.isg_inhibited_cycles > 0
    assert compiled.status == python.status
    assert np.array_equal(compiled.counters, python.counters)


def test_the_isg_is_planned_out_while_the_bms_is_silent():
    cal = config.load_calibration()
    node = HcuNode(CycleWire(status_cycles(180)), CONTRACT, sim.Hcu(cal, sim.RunOptions()), 0.01)
    modes, limits = [], []
    for _ in range(180):
        node.step()
        modes.append(None if node.last_cmd is None else int(node.last_cmd["isg_mode"]))
        limits.append(node.status.isg_motor_limit)
    # BMS_Status (10 ms) silent from cycle 120: timed out in the third cycle without a frame, back at 150
    assert all(mode == int(IsgMode.OFF) for mode in modes[122:150]) and set(limits[122:150]) == {0.0}
    assert modes[121] != int(IsgMode.OFF) and modes[150] != int(IsgMode.OFF), (modes[121], modes[150])
    assert limits[121] == limits[150] == 40.0 and node.isg_inhibited_cycles == 28
    assert isinstance(node.status, VehicleStatus)
    node.bus.shutdown()


def report_everything(monitors):
    """A `Monitors.run` that reports every result that ran, every cycle (the reference)."""
    def run(memory, supervision, status, commands, established):
        bms_used, _ = peer_results(supervision.counts, supervision.times, monitors.peer_of, established, monitors.seen,
                                   monitors.bad, monitors.bms_status, monitors.scratch, monitors.results,
                                   monitors.settled)
        for peer, row in zip(monitors.peers, monitors.results.tolist()):
            for monitor, result in zip((peer.lost, peer.e2e, peer.range), row):
                if result != NOT_RUN:
                    memory.report(monitor, result == FAILED)
        if bms_used:
            soc = float(status["soc"])
            memory.report("soc:low", soc <= monitors.soc_low)
            memory.report("soc:high", soc >= monitors.soc_high)
            if commands is not None:
                memory.report("contactor", bool(commands["contactor_request"]) and not status["contactor_closed"])
    return run


def test_the_dtc_monitors_skip_only_reports_that_would_change_nothing():
    """The monitors report only the results their debounce counters are not saturated into; the
    fault memory must end every cycle as the reference's, which reports every result that ran,
    through a BMS dropout, a corrupt EMS frame and an ECU reset."""
    cal = config.load_calibration()
    cycles = status_cycles(320)
    seen = {"skipping": [], "reference": []}

    def keep(name):
        def before_step(node):
            if name == "reference" and not hasattr(node, "_reference"):
                node._reference = node.diag.monitors.run = report_everything(node.diag.monitors)
            seen[name].append([(e.status, e.counter, e.failed_cycles) for e in node.diag.memory.entries.values()])
        return before_step

    skipping, _ = run_node(sim.Hcu(cal, sim.RunOptions()), cycles, diag=True, before_step=keep("skipping"))
    reference, _ = run_node(sim.Hcu(cal, sim.RunOptions()), cycles, diag=True, before_step=keep("reference"))
    assert seen["skipping"] == seen["reference"]
    statuses = {row[0] for cycle in seen["skipping"] for row in cycle}
    assert len(statuses) > 2                    # the scenario moved the memory (pending, failed, passed)
    assert skipping.diag.memory.snapshot() == reference.diag.memory.snapshot()


class StallsOnce(InPython):
    """Our strategy, which stops its process once for `stall_s` (as a freeze of the machine would)."""

    def __init__(self, hcu, at: int, stall_s: float):
        super().__init__(hcu)
        self.calls, self.at, self.stall_s = 0, at, stall_s

    def step(self, status):
        self.calls += 1
        if self.calls == self.at:
            time.sleep(self.stall_s)
        return super().step(status)


def test_cycles_missed_while_the_process_was_stopped_are_lost_not_run_back_to_back():
    """Woken 6 cycles late, the HCU runs one cycle and goes on from there on its grid (an ECU task's
    activation limit of one); run back to back, the missed cycles would tick its peers' timeouts
    before they could send."""
    cal = config.load_calibration()
    strategy = StallsOnce(sim.Hcu(cal, sim.RunOptions()), at=10, stall_s=0.065)
    wire = CycleWire(status_cycles(40))
    node = HcuNode(wire, CONTRACT, strategy, 0.01)
    node.run(max_cycles=40)
    wire.shutdown()
    assert node.cycles_since_start == 40 and strategy.calls > 10
    assert 5 <= node.missed_cycles <= 12, node.missed_cycles
    assert "cycles missed" in node.report()
