"""The plant process: plant, EMS/MCU/TCU/BMS, chassis nodes, driver and drive cycle on a bus.

One loop thread does everything, on a drift-free step grid (`EventClock`: plant step n is due at
t0 + n·dt/K in wall time, K = time scale), and it works only at events: the start of a controller
cycle, a status frame due (each message at its DBC cycle time and at its offset in the cycle, the
DBC's GenMsgStartDelayTime), and a fault of the injector that acts per step (delayed frames, a
flood). Between events it sleeps; the HCU's frames wait in the bus's socket until the next event
reads them. At the start of controller cycle k it

1. integrates the previous cycle's plant steps in one compiled call (`loop.plant_steps`: the
   actuators are held through a cycle, so nothing between the events needs them one by one);
2. supervises the four HCU command messages (3 cycles without a fresh frame: timed out) and, for
   an ECU whose command message is timed out, substitutes the DBC start values (the safe state:
   no ISG torque, engine torque request dropped to idle control, clutch opened; the BMS holds its
   contactor state, see the DBC comments);
3. runs the plant side of the closed loop (`loop.plant_side_cycle`: the driver, the status the
   frames carry, the ECUs applying the latest commands), the same compiled code the offline loop runs,
   and packs the cycle's status frames from the status record; 2 and 3 are one compiled call
   (`shell.plant_cycle`).

A cycle start that the bench itself reaches a whole cycle or more late (the plant process or the
machine stopped, and the loop catches up) does not advance the command supervision: the HCU could
not have answered in it, and the bench does not blame the HCU for its own stall
(`LATE_CYCLES_NOT_COUNTED`; `late_cycles` in the summary counts them).

Each event first reads every HCU frame that came before it; each is checked (CRC, alive counter,
range) and filed with the plant step it came in (from its timestamp); a status frame carries the
status of its cycle, with its counter and CRC. Commands take effect at the next cycle start, status frames
leave at their steps, and the plant integrates the same steps with the same actuators as a loop
that woke every step would: `tests/test_stepping_equivalence.py` holds this shell to such a loop's
frames and timeseries bit for bit. This shell owns frames, supervision and the clock; none of
the physics.
"""

from __future__ import annotations

import bisect
import math
import sys
import time
from dataclasses import dataclass

import can
import numpy as np

from isg_hil import config, loop, sim
from isg_hil.bus.codec import BusContract
from isg_hil.bus.fields import FieldSlots, pack_fields
from isg_hil.bus.packing import FramePacker
from isg_hil.bus.supervision import Supervision
from isg_hil.bus.trace import TraceWriter
from isg_hil.bus.wire import FLAG_ERROR, FLAG_REMOTE, RECORD, flags_of, message_of
from isg_hil.cycles import DriveCycle
from isg_hil.driver.scripted import NO_SCRIPT
from isg_hil.options import RunOptions
from isg_hil.realtime.cpu import CpuClock
from isg_hil.realtime.loop import EventClock, HeldCollector, SystemTimebase, sched_fifo_in_effect, try_realtime_priority
from isg_hil.shell.common import MessageBook, ShellError, StopFlag, drain_records, send_frames, send_records
from isg_hil.shell.plant_cycle import KEEP, plant_cycle_start

SCALE_HELD_WITHOUT_FIFO = 5.0     # measured on 2 cores under the normal scheduler (docs/bus.md)


STALL_RECORDED_S = 1e-3           # an event this late (wall time) or later is recorded as a bench stall
# late cycle starts in a row left uncounted (module docstring); a bench that stays behind longer
# does not keep the time scale, and its supervision counts again
LATE_CYCLES_NOT_COUNTED = 10


@dataclass
class RealtimeOptions:
    time_scale: float = 1.0
    hcu_wait_s: float = 30.0          # wall seconds to wait for the HCU's first valid frames
    timeout_cycles: int = 3           # command supervision: cycles without a fresh frame
    spin_s: float = 0.0               # spin this long before each deadline (BENCHMARKS.md: not worth its CPU)
    priority: bool = True             # ask for SCHED_FIFO (`try_realtime_priority`); a simulated run does not


class StallLog:
    """The bench's own overruns: runs of events that came `STALL_RECORDED_S` or more late,
    as [first step's simulated time, last step's, worst lateness in wall ms]. A harness verdict over
    a window that holds a long one is not a verdict on the HCU (`testing/plugin.py`)."""

    def __init__(self, step_s: float, limit: int = 50_000):
        self.step_s, self.limit = step_s, limit
        self.episodes: list[list[float]] = []
        self.dropped = 0

    def note(self, t: float, late_s: float) -> None:
        last = self.episodes[-1] if self.episodes else None
        if last is not None and t - last[1] <= 2.5 * self.step_s:
            last[1], last[2] = t, max(last[2], round(late_s * 1e3, 3))
        elif len(self.episodes) < self.limit:
            self.episodes.append([t, t, round(late_s * 1e3, 3)])
        else:
            self.dropped += 1


class PlantProcess:
    def __init__(self, bus: can.BusABC, bus_config: dict, contract: BusContract, cal: config.Calibration,
                 cycle: DriveCycle, opts: RunOptions, realtime: RealtimeOptions,
                 trace: TraceWriter | None = None, stop: StopFlag | None = None, script: np.ndarray = NO_SCRIPT,
                 timebase=None):
        sim.check_cycle_sampling(cycle, opts)
        # no wake for a frame: frames wait in the socket until the next event reads them
        self.timebase = timebase if timebase is not None else SystemTimebase()      # a test's may be simulated
        self.bus, self.bus_config, self.contract, self.cal = bus, bus_config, contract, cal
        self.cycle, self.opts, self.realtime = cycle, opts, realtime
        self.trace = trace
        self.stop = stop if stop is not None else StopFlag()
        self.records = sim.Records.of(cal, opts)
        self.records.params[0]["answer_delay"] = 1     # commands applied at k answer the status of k - 1 (or older)
        self.script = script                           # scripted pedals per cycle (`driver.scripted`)
        self.commands = contract.commands
        self.command_by_id = {c.frame_id: (m, c) for m, c in enumerate(contract.commands)}
        # the latest valid value of each command signal is `supervision.values`
        self.supervision = Supervision(contract.commands, realtime.timeout_cycles)
        self.supervisors = self.supervision.supervisors
        table = self.supervision.table
        # the applied command values go into the commands record field by field, in its order
        self.command_rows = np.array([table.row_of[name] for name in self.records.commands.dtype.names], dtype=np.int64)
        self.command_slots = FieldSlots(self.records.commands, self.records.commands.dtype.names)
        self.hold_last = np.array([c.hold_last_on_timeout for c in contract.commands], dtype=np.bool_)
        self.cmd_values = table.safe_values.copy()      # what the ECUs apply this cycle, per signal row
        self.status_codecs = contract.status
        self.status_every = []
        for codec in self.status_codecs:
            ratio = codec.cycle_s / opts.cycle_s
            if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
                raise ShellError(f"{codec.name}: cycle time {codec.cycle_s * 1000:g} ms is not a multiple "
                                 f"of the ECU cycle {opts.cycle_s * 1000:g} ms")
            self.status_every.append(int(round(ratio)))
        steps = int(self.records.params[0]["steps"])
        self.steps_per_cycle = steps
        self.status_offset = [self._offset_steps(codec) for codec in self.status_codecs]
        self.counters = np.zeros(len(self.status_codecs), dtype=np.int64)     # each message's next alive counter
        self.status_packer = FramePacker(self.status_codecs)
        # the status frames are packed straight from the status record
        self.status_slots = FieldSlots(self.records.status, [field for _, _, field in self.status_packer.names])
        self.status_values = np.zeros(len(self.status_packer.names))
        self.packed = memoryview(self.status_packer.out).cast("B")
        self.status_ids = [c.frame_id for c in self.status_codecs]
        self.ready: list[bytes] = [b""] * len(self.status_codecs)      # this cycle's status payloads
        # per cycle k, (offset, status messages due) in step order, repeating every `len(self.due)` cycles
        self.due = [self._due_in(k) for k in range(math.lcm(*self.status_every))]
        self.book = MessageBook([c.name for c in contract.commands + contract.status],
                                [c.cycle_s for c in contract.commands + contract.status], realtime.time_scale)
        self.safe_state_s = 0.0
        self.in_safe_state = False
        self.cycles_done = 0
        self.clock: EventClock | None = None
        self.cpu = CpuClock()                          # the plant process's own CPU seconds in the loop
        self.model_s = 0.0                             # wall seconds inside the compiled model's calls
        self.hcu_pid: int | None = None
        self.t = 0.0                                   # simulated time of the current step
        self.watch = None                              # () -> reason the HCU cannot answer, or None
        self.started_wall: float | None = None         # time.time() when the cycle started
        self.ended_wall: float | None = None           # time.time() when its loop ended
        self.injector = None                           # a shell.faults.FaultInjector, or None
        self.plant_fmu = None                          # an fmu.plant_fmu.FmuPlant stepping instead of ours
        self.failure: str | None = None                # why the run ended early (a failed FMU step)
        self.on_cycle = None                           # (t) -> None, once per controller cycle (bench control)
        self.on_snapshot = None                        # (dict) -> None, about every 0.2 s wall (the dashboard)
        self.safe_state_events: list[list[float | None]] = []   # [entered, left] in simulated seconds
        self.stalls = StallLog(opts.dt)
        self.late_cycles = 0                           # cycle starts not counted by the command supervision
        self._behind = 0                               # cycle starts a cycle or more late, in a row
        sim.compile_plant_side(cal, opts, cycle, script)
        self._load_cycle_start()

    def _load_cycle_start(self) -> None:
        """Load (or compile) the cycle start's compiled call now, not in the first real-time cycle:
        one call on scratch copies of everything it writes."""
        r, sup, packer = sim.Records.of(self.cal, self.opts), self.supervision, self.status_packer
        log, rows = sim.log_arrays(2, self.opts)
        commands = FieldSlots(r.commands, r.commands.dtype.names)
        status = FieldSlots(r.status, [field for _, _, field in packer.names])
        plant_cycle_start(sup.counts.copy(), sup.times.copy(), 0.0, sup.valid.copy(), self.hold_last, sup.first,
                          sup.end, sup.values.copy(), sup.table.safe_values, self.cmd_values.copy(), self.command_rows,
                          *commands.views, r.params, r.state, r.status, r.commands, 0,
                          *sim.cycle_arrays(self.cycle.truncated(2)), self.script[:2], sim.NO_BAND, sim.NO_BAND, log,
                          rows, KEEP, *status.views, self.status_values.copy(), packer.signals, packer.messages,
                          packer.crc_tables, np.zeros(0, dtype=np.int64), self.counters.copy(), packer.out.copy())

    def _offset_steps(self, codec) -> int:
        """The plant step inside the ECU cycle at which `codec`'s frames leave (its DBC
        GenMsgStartDelayTime): a whole number of plant steps, before the cycle's end."""
        steps = codec.offset_s / self.opts.dt
        if abs(steps - round(steps)) > 1e-6 or not 0 <= round(steps) < self.steps_per_cycle:
            raise ShellError(f"{codec.name}: GenMsgStartDelayTime {codec.offset_s * 1000:g} ms is not a whole "
                             f"number of plant steps ({self.opts.dt * 1000:g} ms) below the ECU cycle "
                             f"({self.opts.cycle_s * 1000:g} ms)")
        return int(round(steps))

    @property
    def state(self):
        """The plant side's state record (`records.STATE`)."""
        return self.records.state[0]

    # --- frames --------------------------------------------------------------------------------
    def receive(self, clock: EventClock | None = None) -> None:
        """Read every frame the bus holds now. Each HCU frame is checked (length, CRC, alive counter,
        range) and filed with the plant step it arrived in, from its timestamp, on `clock`'s step
        grid (without a clock: the current step)."""
        trace, book, injector = self.trace, self.book, self.injector
        records = drain_records(self.bus)
        if not records or (injector is not None and not injector.incoming_allowed()):
            return                                     # nothing, or the HCU's link is cut: its frames never arrive
        self.supervision.receive(records)              # the command frames, checked and decoded at once
        t, dt = self.t, self.opts.dt
        if clock is not None:
            tb = self.timebase
            to_perf = tb.perf() - tb.wall()            # a frame's wall timestamp on the loop's clock
            last = clock.last
        for stamp, frame_id, flags, dlc, data in RECORD.iter_unpack(records):
            if trace is not None:
                trace.write_frame(stamp, frame_id, flags, data[:dlc])
            command = self.command_by_id.get(frame_id)
            if command is None or flags & (FLAG_ERROR | FLAG_REMOTE):
                if frame_id in self.contract.diagnostic_names:
                    book.diagnostic_frames += 1        # a tester talking to the HCU: traced, not ours
                else:
                    book.unknown_frames += 1
                continue
            book.received(command[0], t if clock is None else min(clock.step_at(stamp + to_perf), last) * dt)

    def _due_in(self, k: int) -> tuple[list[int], dict[int, list[int]], np.ndarray]:
        """The event offsets (plant steps) of cycle `k`, ending with `steps_per_cycle`, the status
        messages due at each offset (indices into `status_codecs`, in send order), and all of them
        in send order (what the cycle's start encodes)."""
        by_offset: dict[int, list[int]] = {}
        for i in range(len(self.status_codecs)):
            if k % self.status_every[i] == 0:
                by_offset.setdefault(self.status_offset[i], []).append(i)
        in_order = np.array([i for _, due in sorted(by_offset.items()) for i in due], dtype=np.int64)
        return sorted({0, *by_offset}) + [self.steps_per_cycle], by_offset, in_order

    def prepare_status(self, messages: np.ndarray) -> None:
        """Encode this cycle's frames of these status messages (indices into `status_codecs`) at once,
        from the status record, each with its next counter: they all carry the status of the cycle's
        start, whenever they leave."""
        packer = self.status_packer
        bad = pack_fields(*self.status_slots.views, self.status_values, packer.signals, packer.messages,
                          packer.crc_tables, messages, self.counters, packer.out)
        self._take_payloads(messages, bad)

    def _take_payloads(self, messages: np.ndarray, bad: int) -> None:
        """The payloads the packer wrote for `messages`, ready to send (`bad`: -1, or the packer row
        of a value that is not finite)."""
        packer = self.status_packer
        if bad >= 0:
            message, signal, field = packer.names[bad]
            raise ShellError(f"{message}.{signal}: {field} = {float(self.status_values[bad])!r} is not a finite value")
        packed, lengths = self.packed, packer.lengths
        for k, i in enumerate(messages.tolist()):
            self.ready[i] = bytes(packed[8 * k: 8 * k + lengths[i]])

    def send_status(self, messages: list[int]) -> None:
        """Send the prepared frames of these status messages now, in this order, in one write."""
        wall, t, injector, trace = self.timebase.wall(), self.t, self.injector, self.trace
        pack, ids, first = RECORD.pack, self.status_ids, len(self.commands)
        frames, sent = [], []
        for i in messages:
            frame_id, payload, flags = ids[i], self.ready[i], 0
            if injector is not None and injector.touches(frame_id):
                msg = injector.outgoing(message_of(wall, frame_id, 0, payload, rx=False), t)
                if msg is None:
                    continue
                frame_id, payload, flags = msg.arbitration_id, bytes(msg.data), flags_of(msg)
            frames.append((frame_id, flags, payload))
            sent.append(first + i)
        self.book.sent(sent, t, wall)
        try:
            send_records(self.bus, b"".join([pack(wall, frame_id, flags, len(payload), payload)
                                             for frame_id, flags, payload in frames]))
        except can.CanError as exc:
            ids_text = ", ".join(f"0x{frame_id:03X}" for frame_id, _, _ in frames)
            raise ShellError(f"cannot send {ids_text} on {self.bus.channel_info}: {exc}") from None
        if trace is not None:
            for frame_id, flags, payload in frames:
                trace.write_frame(wall, frame_id, flags, payload, rx=False)

    def _send(self, msgs: list[can.Message]) -> None:
        try:
            send_frames(self.bus, msgs)
        except can.CanError as exc:
            ids = ", ".join(f"0x{m.arbitration_id:03X}" for m in msgs)
            raise ShellError(f"cannot send {ids} on {self.bus.channel_info}: {exc}") from None
        if self.trace is not None:
            for msg in msgs:
                self.trace.write(msg)

    def supervise_commands(self) -> bool:
        """Pick, per command message, the received or the safe values, into the commands record;
        True if all are valid."""
        return self.supervision.tick_and_apply(self.opts.cycle_s, self.hold_last, self.cmd_values, self.command_rows,
                                               self.command_slots)

    # --- the run -------------------------------------------------------------------------------
    def wait_for_hcu(self) -> None:
        """Send status frames with the plant held until every HCU command message is valid."""
        tb = self.timebase
        clock = EventClock(self.opts.cycle_s / self.realtime.time_scale, self.realtime.spin_s, timebase=tb)
        clock.start()
        deadline = tb.perf() + self.realtime.hcu_wait_s
        r = self.records
        k = 0
        while not self.stop:
            clock.wait_for(k)
            self.receive()
            if self.on_cycle is not None:
                self.on_cycle(self.t)
            if self.supervise_commands():
                return
            loop.report_status(r.params, r.state, r.status)
            due = [i for i in range(len(self.status_codecs)) if k % self.status_every[i] == 0]
            self.prepare_status(np.array(due, dtype=np.int64))
            self.send_status(due)
            if self.trace is not None:
                self.trace.maybe_flush()
            k += 1
            reason = self.watch() if self.watch is not None else None
            if reason:
                raise ShellError(reason)
            if tb.perf() > deadline:
                missing = [c.name for c, s in zip(self.commands, self.supervisors) if s.timed_out]
                raise ShellError(f"no valid HCU frames on {self.bus.channel_info} after "
                                 f"{self.realtime.hcu_wait_s:g} s (missing: {', '.join(missing)}); is an HCU running?")

    def run(self) -> sim.RunResult:
        opts, tb = self.opts, self.timebase
        self.log, self.rows = sim.log_arrays(len(self.cycle.speed_m_s), opts)
        # touched now: no page faults in the loop, the run's memory fixed up front
        self.log.fill(0.0), self.rows.fill(0.0)
        capacity = max(1 << 16, int(4 * self.realtime.time_scale / opts.dt))
        self.clock = clock = EventClock(opts.dt / self.realtime.time_scale, self.realtime.spin_s, capacity, tb)
        if self.realtime.priority:
            clock.features = try_realtime_priority()
        if self.realtime.time_scale > SCALE_HELD_WITHOUT_FIFO and not sched_fifo_in_effect(clock.features):
            print(f"isg-hil: warning: time scale {self.realtime.time_scale:g} without SCHED_FIFO "
                  f"(in effect: {', '.join(clock.features)}): on two cores expect HCU timeouts "
                  f"above {SCALE_HELD_WITHOUT_FIFO:g}x", file=sys.stderr, flush=True)
        self.wait_for_hcu()
        self.book.restart_wall()                       # periods count from the run's start
        with HeldCollector() as collector:
            return self._loop(collector)

    def _loop(self, collector: HeldCollector) -> sim.RunResult:
        opts, r, tb, clock = self.opts, self.records, self.timebase, self.clock
        steps = self.steps_per_cycle
        n = len(self.cycle.speed_m_s)
        speed, gears, clutch_open, gear_change = sim.cycle_arrays(self.cycle)
        log, rows = self.log, self.rows
        self.cpu.start()
        started = tb.perf()
        clock.start()
        self.started_wall = tb.wall()
        injector, wall_dt = self.injector, opts.dt / self.realtime.time_scale
        snapshot_every = max(1, int(round(0.2 * self.realtime.time_scale / opts.cycle_s)))
        s = r.state[0]
        due, period = self.due, len(self.due)
        for k in range(n):
            if k > 0:                                  # the previous cycle's steps, actuators held
                t_model = tb.perf()
                if self.plant_fmu is None:
                    loop.plant_steps(r.params, r.state, steps)
                else:
                    try:
                        self.plant_fmu.advance(r.state, steps)     # one doStep of the cycle's steps
                    except ValueError as exc:                     # FmuError: the run so far is kept
                        self.failure = str(exc)
                        break
                self.model_s += tb.perf() - t_model
            if self.stop:
                break
            first, (offsets, messages, in_order) = k * steps, due[k % period]
            j = 0
            while j < steps:
                late = clock.wait_for(first + j)
                self.t = (first + j) * opts.dt
                if late >= STALL_RECORDED_S:
                    self.stalls.note(self.t, late)
                self.receive(clock)                    # all that came before this event
                if j == 0:
                    self._cycle_start(k, late, s, speed, gears, clutch_open, gear_change, log, rows, snapshot_every,
                                      in_order)
                    collector.between_cycles()
                if j in messages:
                    self.send_status(messages[j])
                if injector is not None:
                    extra = injector.extra_frames(self.t, wall_dt, tb.wall())
                    if extra:
                        self._send(extra)
                    if injector.pause_due_s:
                        tb.sleep(injector.pause_due_s)
                        injector.pause_due_s = 0.0
                    if injector.acts_per_step():         # delayed frames or a flood: every step is an event
                        j += 1
                        continue
                j = offsets[bisect.bisect_right(offsets, j)]
        self.ended_wall = tb.wall()                    # the loop's end; assembling the results follows
        self.cpu.stop()
        return sim.result_of(self.cycle, opts, s, log, rows, tb.perf() - started)

    def _cycle_start(self, k, late, s, speed, gears, clutch_open, gear_change, log, rows, snapshot_every,
                     in_order) -> None:
        """Controller cycle k begins, `late` wall seconds after its time: supervise the commands (by
        a cycle, or by nothing in the bench's own catch-up, `LATE_CYCLES_NOT_COUNTED`), run the plant
        side with them, pack the cycle's status frames (`in_order`), all in one compiled call
        (`shell.plant_cycle`)."""
        opts, r, injector, sup, packer = self.opts, self.records, self.injector, self.supervision, self.status_packer
        if self.on_cycle is not None:
            self.on_cycle(self.t)
        self._behind = self._behind + 1 if late * self.realtime.time_scale >= opts.cycle_s else 0
        catching_up = 0 < self._behind <= LATE_CYCLES_NOT_COUNTED
        self.late_cycles += catching_up
        t_model = self.timebase.perf()
        all_valid, sup.all_ever_valid, bad = plant_cycle_start(
            sup.counts, sup.times, 0.0 if catching_up else opts.cycle_s, sup.valid, self.hold_last, sup.first,
            sup.end, sup.values, sup.table.safe_values, self.cmd_values, self.command_rows, *self.command_slots.views,
            r.params, r.state, r.status, r.commands, k, speed, gears, clutch_open, gear_change, self.script,
            sim.NO_BAND, sim.NO_BAND, log, rows, KEEP if injector is None else int(injector.contactor_open > 0),
            *self.status_slots.views, self.status_values, packer.signals, packer.messages, packer.crc_tables, in_order,
            self.counters, packer.out)
        self.model_s += self.timebase.perf() - t_model
        self._enter_or_leave_safe_state(not all_valid)
        if self.in_safe_state:
            self.safe_state_s += opts.cycle_s
        self._take_payloads(in_order, bad)
        self.cycles_done = k + 1
        if self.on_snapshot is not None and k % snapshot_every == 0:
            self.on_snapshot(self.snapshot(k))
        if self.trace is not None:
            self.trace.maybe_flush()

    def snapshot(self, k: int) -> dict:
        """Plain numbers for the live dashboard (cheap: called every 0.2 s of wall time)."""
        from isg_hil.bus.selection import describe
        from isg_hil.driver.base import STATES
        from isg_hil.metrics import tolerance_band
        from isg_hil.signals import ClutchState, EngineState
        from isg_hil.units import RPM

        if not hasattr(self, "_band"):
            self._band = tolerance_band(self.cycle.speed_m_s * 3.6, self.opts.cycle_s, self.cycle.tolerance_kmh)
        st = self.state
        clock = self.clock
        recent = clock.lateness.recent(int(1.0 / clock.period)) * 1e6
        messages = {}
        supervisors = {x.codec.name: x for x in self.supervisors}
        for codec in self.commands + self.status_codecs:
            times = self.book.recent(codec.name)
            period = float(np.median(np.diff(times))) * 1000.0 if len(times) > 2 else None
            sup = supervisors.get(codec.name)
            messages[codec.name] = {"period_ms": period, "cycle_ms": codec.cycle_s * 1000.0,
                                    "e2e": sup.e2e_errors + sup.range_errors if sup else 0,
                                    "timeouts": sup.timeouts if sup else 0}
        return {
            "cycle": self.cycle.name, "t": k * self.opts.cycle_s, "t_end": self.cycle.duration_s,
            "time_scale": self.realtime.time_scale, "bus": describe(self.bus_config), "hcu_pid": self.hcu_pid,
            "v_kmh": float(st["v"]) * 3.6, "v_target_kmh": float(self.cycle.speed_m_s[k] * 3.6),
            "band_low_kmh": float(self._band[0][k]), "band_high_kmh": float(self._band[1][k]),
            "alpha": float(st["alpha"]), "beta": float(st["beta"]), "driver_state": STATES[st["driver_state"]],
            "gear": int(st["act_gear"]), "clutch": ClutchState(st["clutch_state"]).name,
            "engine_rpm": float(st["omega"]) / RPM, "engine_Nm": float(st["brake_torque"]),
            "engine_state": EngineState(st["engine_state"]).name, "isg_rpm": float(st["omega"]) / RPM,
            "isg_Nm": float(st["act_isg_torque"]), "soc": float(st["soc"]),
            "fuel_g": float(st["fuel_kg"]) * 1000.0, "distance_km": float(st["distance_m"]) / 1000.0, "messages": messages,
            "jitter_us_p99": float(np.percentile(recent, 99)) if recent.size else 0.0,
            "jitter_us_max": clock.lateness.max * 1e6,
            "deadline_misses": clock.misses, "safe_state_s": self.safe_state_s, "in_safe_state": self.in_safe_state,
        }

    def _enter_or_leave_safe_state(self, safe: bool) -> None:
        if safe and not self.in_safe_state:
            self.safe_state_events.append([round(self.t, 4), None])
        elif not safe and self.in_safe_state and self.safe_state_events:
            self.safe_state_events[-1][1] = round(self.t, 4)
        self.in_safe_state = safe

    def bus_summary(self) -> dict:
        stats = self.clock.stats().as_dict() if self.clock is not None else {}
        sup = self.supervisors
        return {
            "interface": self.bus_config.get("interface"), "channel": self.bus_config.get("channel"),
            "time_scale": self.realtime.time_scale, "hcu_pid": self.hcu_pid,
            "messages": self.book.summary(),
            "e2e_errors": sum(x.e2e_errors for x in sup),
            "e2e": {x.codec.name: {"crc": x.crc_errors, "counter": x.counter_errors, "length": x.length_errors,
                                   "range": x.range_errors,
                                   "lost_frames": x.lost_frames, "timeouts": x.timeouts} for x in sup},
            "timeouts": sum(x.timeouts for x in sup),
            "safe_state_s": round(self.safe_state_s, 3),
            "safe_state_events": self.safe_state_events,
            "unknown_frames": self.book.unknown_frames,
            "diagnostic_frames": self.book.diagnostic_frames,
            "loop": stats,
            "bench_stalls": self.stalls.episodes, "bench_stalls_dropped": self.stalls.dropped,
            "late_cycles": self.late_cycles,
            "cpu_per_sim_s": self.cpu_figures(),
            "host_steal_pct": self.cpu.steal_pct,
            "status_period_error_ms": self.book.period_errors(),
        }

    def cpu_figures(self) -> dict:
        """CPU seconds per simulated second of each watched process in the loop, and `model`: the
        compiled model's own calls (wall time inside them, with the supervision and packing of the
        cycle start's call), the floor of what the plant could cost."""
        simulated = self.cycles_done * self.opts.cycle_s
        figures = self.cpu.per_simulated_second(simulated)
        figures["model"] = round(self.model_s / simulated, 5) if simulated > 0 else None
        return figures
