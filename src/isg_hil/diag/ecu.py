"""The diagnostic side of an ECU process: monitors -> fault memory -> memory file, and UDS over ISO-TP.

The HCU process calls `cycle` once per control cycle, after it sent its commands (diagnostics
never delay a command frame): the monitors report, the fault memory moves its bits, a changed
memory is handed to the file writer, and the UDS requests that arrived since the last cycle are
answered. At 1x a request is answered within one HCU cycle (10 ms), well inside P2 (50 ms).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import can

from isg_hil.bus.codec import BusContract
from isg_hil.config import HcuDiagnostics
from isg_hil.diag import dids
from isg_hil.diag.dtc import FaultMemory, dtc_table
from isg_hil.diag.memory_file import MemoryFile
from isg_hil.diag.monitors import Monitors
from isg_hil.diag.server import UdsServer, software_version
from isg_hil.diag.transport import ServerTransport


class DiagnosticServer:
    def __init__(self, contract: BusContract, settings: HcuDiagnostics, memory_path: Path | None,
                 send: Callable[[can.Message], None], strategy: str = "rule", clock: Callable[[], float] = time.monotonic):
        if contract.diagnostics is None:
            raise ValueError(f"{contract.path}: no diagnostic messages (DiagRequest/DiagResponse) for the HCU's UDS")
        senders = list(dict.fromkeys(c.sender for c in contract.status))
        self.memory = FaultMemory(dtc_table(senders, settings), settings)
        self.file = MemoryFile(memory_path) if memory_path is not None else None
        self.warnings: list[str] = []
        if self.file is not None:
            saved = self.file.load()
            self.warnings += self.file.errors
            if saved is not None:
                self.memory.restore(saved)
        self.memory.start_operation_cycle()          # this start is an operation cycle
        self.monitors = Monitors(contract, settings)
        self.transport = ServerTransport(contract.diagnostics, send)
        self.clock = clock
        self.strategy_code = dids.STRATEGIES.index(strategy) if strategy in dids.STRATEGIES else 0xFF
        self._live: tuple | None = None              # this cycle's (status, commands, flags, cycles)
        self.server = UdsServer(settings, self.memory, self.live_values, self._clear, software_version())
        self.saved_generation = 0
        self._save()

    def wants(self, frame_id: int) -> bool:
        return frame_id in self.transport.ids_handled

    def on_frame(self, msg: can.Message) -> None:
        self.transport.on_frame(msg)

    def cycle(self, supervision, status, commands, established: bool, flags: Callable[[], int], cycles: int) -> None:
        """One HCU cycle: the monitors on the status messages' `supervision` (`bus.supervision`),
        then the UDS requests that came. `status` and `commands` are the HCU's records
        (`records.STATUS`, `records.COMMANDS` elements, read by field name); `commands` is None
        before the first commands; `flags()`: DID 0104's bits of this cycle."""
        self.monitors.run(self.memory, supervision, status, commands, established)
        self._live = status, commands, flags, cycles
        now = self.clock()
        for payload, functional in self.transport.process():
            for answer in self.server.handle(payload, functional, now):
                self.transport.send(answer)
        for answer in self.server.poll(now):
            self.transport.send(answer)
        if self.memory.changed:
            self._save()

    def live_values(self) -> dict:
        """The DIDs' values of this cycle, read when a request needs them (most cycles have none)."""
        if self._live is None:
            return {}
        status, commands, flags, cycles = self._live
        return {dids.SOC: float(status["soc"]),
                dids.ENGINE_MODE: int(commands["engine_mode"]) if commands is not None else 0,
                dids.ISG_MODE: int(commands["isg_mode"]) if commands is not None else 0,
                dids.STRATEGY: self.strategy_code, dids.DEGRADED: flags(), dids.CYCLES: cycles,
                "vehicle_moving": bool(status["vehicle_speed"] > 0.1)}

    def _save(self) -> None:
        self.memory.changed = False
        if self.file is not None:
            self.saved_generation = self.file.save(self.memory.snapshot())

    def _clear(self, group: int) -> Callable[[], bool | None]:
        """ClearDiagnosticInformation: clear, write, and answer once the file has it."""
        self.memory.clear(group)
        self._save()
        if self.file is None:
            return lambda: True
        generation, errors_before = self.saved_generation, len(self.file.errors)
        return lambda: (len(self.file.errors) == errors_before) if self.file.written(generation) else None

    def new_operation_cycle(self) -> None:
        """After an ECUReset: the memory sees a new operation cycle, the session is default."""
        self.memory.start_operation_cycle()
        self.server.session = 0x01
        self._save()

    def close(self) -> None:
        if self.file is not None:
            if self.memory.changed:
                self._save()
            self.file.close()
            self.warnings += self.file.errors

    def report(self) -> str:
        s = self.server.stats
        held = [f"{d.name}=0x{st:02X}" for d, (_, st) in zip(self.memory.table, self.memory.supported())
                if st & 0x2F]
        nrc = ", ".join(f"0x{c:02X}x{n}" for c, n in sorted(s.negative.items())) or "none"
        tp = sum(self.transport.errors.values())
        return (f"diag: {s.requests} UDS requests ({s.positive} positive, NRC {nrc}), {tp} ISO-TP errors, "
                f"DTCs {' '.join(held) or 'none'}")
