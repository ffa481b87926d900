"""The HCU process: our HCU strategy behind a `can.Bus`, knowing the car only through frames.

Every HCU cycle (10 ms of simulated time, 10 ms / K of wall time): drain the bus, check each
status frame (length, CRC, alive counter, range) and decode the fresh ones, all in one compiled
call (`isg_hil.bus.supervision`), into the status record of the last valid values; supervise each
status message (3 cycles without a fresh frame: timed out); run the strategy (`sim.Hcu`: the
compiled `hcu_step` a sweep runs, on the status record); encode the four command messages with
their counters and CRCs and send them. With our compiled strategy all of that but the socket is one
compiled call (`shell.hcu_cycle`); a strategy written in Python (`step(VehicleStatus) ->
HcuCommands`) runs between its two halves.

A cycle's time is its activation, as an ECU's cyclic task has it: woken a whole cycle or more late
(the process, or the machine, was stopped), it runs one cycle now and the missed ones are lost
(`missed_cycles`), as a task with an activation limit of one loses them; it does not run them
back to back, which would tick its peers' timeouts without giving them a chance to send.

It sends nothing until it has seen every status message once (a real HCU waits for its peers
before it commands them). A frame with a signal outside its DBC range counts as a corrupt one.
Its reaction to a silent or corrupt peer: with an EMS, MCU or BMS status message timed out, it
plans without the ISG (both ISG limits taken as zero, ISG commanded off): without the MCU and BMS
it no longer knows what the machine and the battery allow, without the EMS it cannot split the
torque against the engine's; the engine alone takes the driver demand. The other signals keep
their last valid value, and the plant-side ECUs supervise the HCU in turn.

With a `DiagnosticServer` (`isg_hil.diag`) it also keeps a fault memory and answers UDS requests
on the DBC's diagnostic IDs, once per cycle after its commands are out; an ECUReset starts it
again as at power-up (new operation cycle, waiting for its peers, counters from zero).
"""

from __future__ import annotations

import operator
import time

import can
import numpy as np

from isg_hil import records
from isg_hil.bus.codec import BusContract
from isg_hil.bus.packing import FramePacker
from isg_hil.bus.supervision import Supervision
from isg_hil.bus.unpacking import SignalTable
from isg_hil.bus.wire import RECORD, RECORD_SIZE, message_of
from isg_hil.realtime.loop import EventClock, HeldCollector, try_realtime_priority
from isg_hil.shell.common import ShellError, StopFlag, drain_records, send_payloads
from isg_hil.bus.fields import FieldSlots
from isg_hil.shell.hcu_cycle import RESULTS, command_payloads, hcu_frames_cycle, hcu_inputs
from isg_hil.signals import VehicleStatus
from isg_hil.sim import Hcu

ISG_NEEDS = ("EMS", "MCU", "BMS")     # senders without whose status the ISG is switched off


class BusLost(ShellError):
    """The bus closed under the HCU (e.g. the plant that owned the embedded bus has finished)."""


class HcuNode:
    def __init__(self, bus: can.BusABC, contract: BusContract, strategy: Hcu, cycle_s: float,
                 time_scale: float = 1.0, timeout_cycles: int = 3, stop: StopFlag | None = None, diag=None):
        self.bus, self.contract, self.strategy = bus, contract, strategy
        self.cycle_s, self.time_scale = cycle_s, time_scale
        self.timeout_cycles = timeout_cycles
        self.stop = stop if stop is not None else StopFlag()
        self.isg_needs = np.array([m for m, c in enumerate(contract.status) if c.sender in ISG_NEEDS], dtype=np.int64)
        self.status_table = SignalTable(contract.status)
        self.status_rows = np.array([self.status_table.row_of[n] for n in VehicleStatus.__slots__], dtype=np.int64)
        self.command_packer = FramePacker(contract.commands)
        self.command_ids = [c.frame_id for c in contract.commands]
        self.command_lengths = self.command_packer.lengths
        self.all_commands = np.arange(len(contract.commands), dtype=np.int64)     # each cycle sends them all
        # the records the cycle works on, and where their fields lie
        self.status_record = np.zeros(1, dtype=records.STATUS)
        self.status_slots = FieldSlots(self.status_record, VehicleStatus.__slots__)
        self.command_record = np.zeros(1, dtype=records.COMMANDS)
        self.command_slots = FieldSlots(self.command_record, [field for _, _, field in self.command_packer.names])
        self.command_values = np.zeros(len(self.command_packer.names))
        self._command_fields = operator.attrgetter(*records.COMMANDS.names)
        # the command frames as the embedded bus's records, which the compiled cycle packs in place
        # (`wire_data`: each record's 8 data bytes); stamped and sent as they are
        self.wire = np.frombuffer(bytearray(b"".join(RECORD.pack(0.0, c.frame_id, 0, c.length, bytes(8))
                                                     for c in contract.commands)), dtype=np.uint8)
        self.wire_data = self.wire.reshape(-1, RECORD_SIZE)[:, RECORD_SIZE - 8:]
        self._wire_stamps = memoryview(self.wire).cast("d")[::RECORD_SIZE // 8]
        self._wire_bytes = memoryview(self.wire)
        # the embedded bus takes the records as they are; a subclass that changes the frames
        # (`command_frames`) sends what it returns, as any other bus does
        self._send_records = (getattr(bus, "send_records", None)
                              if type(self).command_frames is HcuNode.command_frames else None)
        self.results = np.zeros(RESULTS, dtype=np.int64)
        self._peer_bits: list[tuple[int, int]] | None = None      # (frame ID, DID 0104 bit), at first use
        self.diag = diag                     # an isg_hil.diag.DiagnosticServer, or None
        self.cycles = 0
        self.sent = 0
        self.isg_inhibited_cycles = 0
        self.missed_cycles = 0               # cycles not run: the process was stopped past their time
        self.resets = 0
        self.power_up()
        self._load_cycle()

    def power_up(self) -> None:
        """The state of a freshly started HCU: defaults, no peer heard, counters from zero."""
        self.supervision = Supervision(self.contract.status, self.timeout_cycles, self.status_table)
        self.status_slots.put(self.supervision.values, self.status_rows)
        self.counters = np.zeros(len(self.contract.commands), dtype=np.int64)
        self.last_cmd = None
        self.cycles_since_start = 0
        self._bind()

    def _bind(self) -> None:
        """The arrays the compiled cycle works on, in its arguments' order (again after a power-up,
        or when the supervision grew its buffers for a larger batch of frames)."""
        sup, st, cm, packer = self.supervision, self.status_slots, self.command_slots, self.command_packer
        self._supervision_arrays = (sup.slot_of_id, sup.frames, sup.crc_tables, sup.first, sup.end, sup.table.layout,
                                    sup.table.conversion, sup.counts, sup.times, sup.values, sup.foreign,
                                    sup.verdict_buffer)
        self._status_arrays = (sup.valid, self.isg_needs, self.status_rows, *st.views, self.status_record, self.results)
        self._command_arrays = (self.command_record, *cm.views, self.command_values, packer.signals, packer.messages,
                                packer.crc_tables, self.all_commands, self.counters, self.wire_data)
        self._bound_foreign = sup.foreign

    def _load_cycle(self) -> None:
        """Load (or compile) this strategy's compiled cycle now, not in the first real-time cycle: a
        call on no frames and no time, which changes nothing (no message is valid yet)."""
        core = getattr(self.strategy, "core", None)
        if core is not None:
            hcu_frames_cycle(b"", *self._supervision_arrays, 0.0, *self._status_arrays, *core, *self._command_arrays)
        else:
            hcu_inputs(b"", *self._supervision_arrays, 0.0, *self._status_arrays)
            command_payloads(False, *self._command_arrays[:-3], self.all_commands[:0], self.counters, self.wire_data)

    @property
    def status(self) -> VehicleStatus:
        """The status the strategy planned on last (the last valid value of every status signal, the
        DBC start value before the first; the ISG limits zero while a peer it needs is lost)."""
        return records.as_dataclass(self.status_record[0], VehicleStatus)

    def _drain(self) -> bytes:
        try:
            return drain_records(self.bus)
        except Exception as exc:  # each backend has its own way to say the bus is gone
            raise BusLost(f"the bus {self.bus.channel_info} went away: {exc}") from None

    def _foreign(self, records_: bytes, n: int) -> None:
        """The records that are not status frames: a UDS frame goes to the diagnostic server."""
        if self.diag is None:
            return
        for r in self.supervision.foreign[:n].tolist():
            stamp, frame_id, flags, dlc, data = RECORD.unpack_from(records_, r * RECORD_SIZE)
            if self.diag.wants(frame_id):
                self.diag.on_frame(message_of(stamp, frame_id, flags, data[:dlc]))

    def step(self) -> bool:
        """One HCU cycle; False while it is still waiting for its peers."""
        received = self._drain()
        sup = self.supervision
        count = sup.room_for(received)
        if sup.foreign is not self._bound_foreign:
            self._bind()
        core = getattr(self.strategy, "core", None)
        if core is not None:
            bad = hcu_frames_cycle(received, *self._supervision_arrays, self.cycle_s, *self._status_arrays, *core,
                                   *self._command_arrays)
        else:
            hcu_inputs(received, *self._supervision_arrays, self.cycle_s, *self._status_arrays)
        sup.verdicts = sup.verdict_buffer[:count]
        foreign, established, isg_lost = self.results.tolist()     # FOREIGN_RECORDS, ESTABLISHED, ISG_LOST
        established, isg_lost = bool(established), bool(established and isg_lost)
        sup.all_ever_valid = established
        if foreign:
            self._foreign(received, foreign)
        if established:
            if core is None:             # a strategy in Python, between the compiled cycle's two halves
                self.command_record[0] = self._command_fields(self.strategy.step(self.status))
                bad = command_payloads(isg_lost, *self._command_arrays)
            self.control(bad, isg_lost)
        self.cycles_since_start += 1
        if self.diag is not None:
            self._flags_of_cycle = established, isg_lost
            self.diag.cycle(sup, self.status_record[0], self.last_cmd, established, self.cycle_flags,
                            self.cycles_since_start)
            if self.diag.server.reset_requested is not None:
                self.diag.server.reset_requested = None
                self.reset()
        return established

    def reset(self) -> None:
        """ECUReset: start again as at power-up (the strategy's state too)."""
        self.power_up()
        self.strategy.reset()
        self.resets += 1
        if self.diag is not None:
            self.diag.new_operation_cycle()

    def cycle_flags(self) -> int:
        """DID 0104's bits of this cycle (read only when a request asks for them)."""
        return self.degraded_flags(self.supervision.valid, *self._flags_of_cycle)

    def degraded_flags(self, valid, established: bool, isg_lost: bool) -> int:
        """DID 0104's bits; `valid[m]`: status message m is valid."""
        if self._peer_bits is None:
            from isg_hil.diag.dids import ISG_INHIBITED, PEER_BITS, WAITING_FOR_PEERS

            self._flag_bits = WAITING_FOR_PEERS, ISG_INHIBITED
            self._peer_bits = [(m, 1 << PEER_BITS.index(c.sender)) for m, c in enumerate(self.contract.status)
                               if c.sender in PEER_BITS]
        waiting, inhibited = self._flag_bits
        flags = 0 if established else waiting
        flags |= inhibited if isg_lost else 0
        valid = valid.tolist()
        for m, bit in self._peer_bits:
            if not valid[m]:
                flags |= bit
        return flags

    def control(self, bad: int, isg_lost: bool) -> None:
        """Send the command frames the cycle packed (`bad`: -1, or the packer row of a value that is
        not finite)."""
        if isg_lost:
            self.isg_inhibited_cycles += 1
        if bad >= 0:
            message, signal, field = self.command_packer.names[bad]
            raise ValueError(f"{message}.{signal}: {field} = {float(self.command_values[bad])!r} is not a finite value")
        try:
            if self._send_records is not None:   # the embedded bus: the packed records, stamped now
                stamps, now = self._wire_stamps, time.time()
                for k in range(len(stamps)):
                    stamps[k] = now
                self._send_records(self._wire_bytes)
            else:
                send_payloads(self.bus, self.command_frames(self.command_record))
        except (can.CanError, OSError) as exc:
            raise BusLost(f"cannot send the command frames on {self.bus.channel_info}: {exc}") from None
        self.sent += len(self.command_ids)
        self.cycles += 1
        self.last_cmd = self.command_record[0]

    def send_diagnostic(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            raise BusLost(f"cannot send a UDS frame on {self.bus.channel_info}: {exc}") from None

    def command_frames(self, commands) -> list[tuple[int, bytes]]:
        """(ID, payload) of each command frame of this cycle, as packed (each with its message's alive
        counter and its CRC) from the `commands` record."""
        wire, lengths, data = self._wire_bytes, self.command_lengths, RECORD_SIZE - 8
        return [(frame_id, bytes(wire[RECORD_SIZE * k + data: RECORD_SIZE * k + data + lengths[k]]))
                for k, frame_id in enumerate(self.command_ids)]

    def run(self, max_cycles: int | None = None, period_s: float | None = None) -> None:
        """Run one `step` every `period_s` simulated seconds (default: the HCU cycle)."""
        clock = EventClock((period_s or self.cycle_s) / self.time_scale)    # sleeps: frames wait in the socket
        clock.features = try_realtime_priority()
        with HeldCollector() as collector:
            clock.start()
            n = done = 0
            while not self.stop and (max_cycles is None or done < max_cycles):
                late = clock.wait_for(n)
                if late >= clock.period:         # this process was stopped: those activations are lost
                    missed = int(late / clock.period)
                    self.missed_cycles += missed
                    n += missed
                self.step()
                collector.between_cycles()
                n += 1
                done += 1

    def report(self) -> str:
        supervisors = self.supervision.supervisors
        e2e = sum(s.e2e_errors for s in supervisors)
        implausible = sum(s.range_errors for s in supervisors)
        timeouts = sum(s.timeouts for s in supervisors)
        text = (f"hcu: {self.cycles} cycles, {self.sent} frames sent, {e2e} E2E errors, "
                f"{implausible} implausible frames, {timeouts} peer timeouts, ISG inhibited {self.isg_inhibited_cycles} cycles, "
                f"{self.missed_cycles} cycles missed")
        return text + (f"\n{self.diag.report()}" if self.diag is not None else "")
