"""The HCU process: our HCU strategy behind a `can.Bus`, knowing the car only through frames.

Every HCU cycle (10 ms of simulated time, 10 ms / K of wall time): drain the bus, check each
status frame (length, CRC, alive counter, range) and decode the fresh ones, all in one compiled
call (`isg_hil.bus.supervision`), into the `VehicleStatus` of the last valid values; supervise each
status message (3 cycles without a fresh frame: timed out); run the strategy (`sim.Hcu`: the
compiled `hcu_step` a sweep runs, on the status record); encode the four command messages with
their counters and CRCs and send them.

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

import can

from isg_hil.bus.codec import BusContract
from isg_hil.bus.packing import FramePacker
from isg_hil.bus.supervision import Supervision
from isg_hil.bus.unpacking import SignalTable
from isg_hil.bus.wire import RECORD, RECORD_SIZE, message_of
from isg_hil.realtime.loop import EventClock, HeldCollector, try_realtime_priority
from isg_hil.shell.common import ShellError, StopFlag, drain_records, send_payloads
from isg_hil.signals import IsgMode, VehicleStatus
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
        self.isg_needs = [m for m, c in enumerate(contract.status) if c.sender in ISG_NEEDS]
        self.status_table = SignalTable(contract.status)
        self.read_status = self.status_table.reader(VehicleStatus.__slots__)
        self.command_packer = FramePacker(contract.commands)
        self.command_ids = [c.frame_id for c in contract.commands]
        self.command_indices = list(range(len(contract.commands)))
        self._peer_bits: list[tuple[int, int]] | None = None      # (frame ID, DID 0104 bit), at first use
        self.diag = diag                     # an isg_hil.diag.DiagnosticServer, or None
        self.cycles = 0
        self.sent = 0
        self.isg_inhibited_cycles = 0
        self.resets = 0
        self.power_up()

    def power_up(self) -> None:
        """The state of a freshly started HCU: defaults, no peer heard, counters from zero."""
        self.supervision = Supervision(self.contract.status, self.timeout_cycles, self.status_table)
        self.status = self.decoded_status()
        self.counters = {c.frame_id: 0 for c in self.contract.commands}
        self.last_cmd = None
        self.cycles_since_start = 0

    def receive(self) -> None:
        """Check and decode every status frame the bus holds (one compiled call); a UDS frame goes
        to the diagnostic server."""
        try:
            records = drain_records(self.bus)
        except Exception as exc:  # each backend has its own way to say the bus is gone
            raise BusLost(f"the bus {self.bus.channel_info} went away: {exc}") from None
        for r in self.supervision.receive(records):
            stamp, frame_id, flags, dlc, data = RECORD.unpack_from(records, r * RECORD_SIZE)
            if self.diag is not None and self.diag.wants(frame_id):
                self.diag.on_frame(message_of(stamp, frame_id, flags, data[:dlc]))

    def decoded_status(self) -> VehicleStatus:
        """The last valid value of every status signal (the DBC start value before the first)."""
        return VehicleStatus(*self.read_status(self.supervision.values))

    def step(self) -> bool:
        """One HCU cycle; False while it is still waiting for its peers."""
        self.receive()
        self.status = self.decoded_status()
        valid = self.supervision.tick(self.cycle_s)
        established = self.supervision.all_ever_valid
        isg_lost = established and self.control(valid)
        self.cycles_since_start += 1
        if self.diag is not None:
            self.diag.cycle(self.supervision, self.status, self.last_cmd, established,
                            self.degraded_flags(valid, established, isg_lost), self.cycles_since_start)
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

    def degraded_flags(self, valid, established: bool, isg_lost: bool) -> int:
        """DID 0104's bits; `valid[m]`: status message m is valid."""
        from isg_hil.diag.dids import ISG_INHIBITED, PEER_BITS, WAITING_FOR_PEERS

        if self._peer_bits is None:
            self._peer_bits = [(m, 1 << PEER_BITS.index(c.sender)) for m, c in enumerate(self.contract.status)
                               if c.sender in PEER_BITS]
        flags = 0 if established else WAITING_FOR_PEERS
        flags |= ISG_INHIBITED if isg_lost else 0
        for m, bit in self._peer_bits:
            if not valid[m]:
                flags |= bit
        return flags

    def control(self, valid) -> bool:
        """Strategy and command frames; True when the ISG was planned out (a peer it needs is lost).
        `valid[m]`: status message m is valid."""
        isg_lost = not all(valid[m] for m in self.isg_needs)
        if isg_lost:                      # plan without the ISG: the engine takes the whole demand
            self.status.isg_motor_limit = self.status.isg_generator_limit = 0.0
            self.isg_inhibited_cycles += 1
        cmd = self.strategy.step(self.status)
        if isg_lost:
            cmd.isg_mode, cmd.isg_torque_request = IsgMode.OFF, 0.0
        frames = self.command_frames(cmd)
        try:
            send_payloads(self.bus, frames)
        except (can.CanError, OSError) as exc:
            raise BusLost(f"cannot send the command frames on {self.bus.channel_info}: {exc}") from None
        self.sent += len(frames)
        self.cycles += 1
        self.last_cmd = cmd
        return isg_lost

    def send_diagnostic(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            raise BusLost(f"cannot send a UDS frame on {self.bus.channel_info}: {exc}") from None

    def command_frames(self, cmd) -> list[tuple[int, bytes]]:
        """(ID, payload) of each command frame, each with its message's next alive counter and its CRC."""
        counters = self.counters
        payloads = self.command_packer.encode(cmd, self.command_indices, [counters[i] for i in self.command_ids])
        for frame_id in self.command_ids:
            counters[frame_id] += 1
        return list(zip(self.command_ids, payloads))

    def run(self, max_cycles: int | None = None, period_s: float | None = None) -> None:
        """Run one `step` every `period_s` simulated seconds (default: the HCU cycle)."""
        clock = EventClock((period_s or self.cycle_s) / self.time_scale)    # sleeps: frames wait in the socket
        clock.features = try_realtime_priority()
        with HeldCollector() as collector:
            clock.start()
            n = 0
            while not self.stop and (max_cycles is None or n < max_cycles):
                clock.wait_for(n)
                self.step()
                collector.between_cycles()
                n += 1

    def report(self) -> str:
        supervisors = self.supervision.supervisors
        e2e = sum(s.e2e_errors for s in supervisors)
        implausible = sum(s.range_errors for s in supervisors)
        timeouts = sum(s.timeouts for s in supervisors)
        text = (f"hcu: {self.cycles} cycles, {self.sent} frames sent, {e2e} E2E errors, "
                f"{implausible} implausible frames, {timeouts} peer timeouts, ISG inhibited {self.isg_inhibited_cycles} cycles")
        return text + (f"\n{self.diag.report()}" if self.diag is not None else "")
