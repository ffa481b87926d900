"""The HCU's DTCs and its fault memory: ISO 14229-1 status bits, counter debouncing, aging.

A DTC is three bytes (ISO 14229-1 D.1, SAE J2012-DA format): the two-byte code (`U0111`) and a
failure type byte (FTB; J2012-DA category 8, bus signal and message failures: 0x81 invalid serial
data, 0x86 signal invalid, 0x87 missing message; 0x84/0x85 signal below/above allowable range).
`dtc_table` derives the list from the DBC: three monitors per sender of status frames whose
J2012 lost-communication and invalid-data codes are known, plus the SoC window and the contactor.

`FaultMemory` holds one status byte per DTC and moves its bits as ISO 14229-1 D.2 says, once per
HCU cycle from each monitor's result (failed, passed, or not run):

- bit 0 testFailed: set when the debounce counter reaches +fail_cycles, cleared at -pass_cycles;
- bit 1 testFailedThisOperationCycle: set with testFailed, cleared when an operation cycle starts;
- bit 2 pendingDTC: set with testFailed; cleared at the end of an operation cycle whose test
  completed without a failure;
- bit 3 confirmedDTC: set when testFailed was reached in `confirm_cycles` operation cycles;
  cleared by ClearDiagnosticInformation or after `aging_cycles` operation cycles that completed
  without a failure (aging);
- bit 4 testNotCompletedSinceLastClear, bit 6 testNotCompletedThisOperationCycle: set at a clear
  (bit 4) or an operation-cycle start (bit 6), cleared by the first debounced result;
- bit 5 testFailedSinceLastClear: set with testFailed, cleared by a clear only;
- bit 7 warningIndicatorRequested: for DTCs that light the hybrid warning lamp, set with
  confirmedDTC, cleared when an operation cycle completed without a failure.

An operation cycle is one start of the HCU process (`start_operation_cycle`): the end of the
previous one is handled there, since a killed HCU never saw its end.
"""

from __future__ import annotations

from dataclasses import dataclass

from isg_hil.config import Debounce, HcuDiagnostics

TEST_FAILED = 0x01
TEST_FAILED_THIS_CYCLE = 0x02
PENDING = 0x04
CONFIRMED = 0x08
NOT_COMPLETED_SINCE_CLEAR = 0x10
FAILED_SINCE_CLEAR = 0x20
NOT_COMPLETED_THIS_CYCLE = 0x40
WARNING_INDICATOR = 0x80
#: the status bits this server supports (DTCStatusAvailabilityMask of 0x19 responses): all eight
AVAILABILITY_MASK = 0xFF
STATUS_NAMES = {TEST_FAILED: "testFailed", TEST_FAILED_THIS_CYCLE: "testFailedThisOperationCycle",
                PENDING: "pendingDTC", CONFIRMED: "confirmedDTC",
                NOT_COMPLETED_SINCE_CLEAR: "testNotCompletedSinceLastClear",
                FAILED_SINCE_CLEAR: "testFailedSinceLastClear",
                NOT_COMPLETED_THIS_CYCLE: "testNotCompletedThisOperationCycle",
                WARNING_INDICATOR: "warningIndicatorRequested"}
#: the status of a DTC whose test never ran since the memory was cleared (ISO 14229-1 D.2)
INITIAL_STATUS = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE

#: SAE J2012 codes per sender: (lost communication, invalid data received); the node names are
#: the DBC's. APS (a CAN accelerator pedal module) has no generic J2012 code: manufacturer codes.
PEER_CODES = {
    "EMS": ("U0100", "U0401"),     # ECM/PCM "A"
    "TCU": ("U0101", "U0402"),     # transmission control module "A"
    "GSL": ("U0103", "U0404"),     # gear shift control module "A"
    "MCU": ("U0110", "U0411"),     # drive motor control module "A"
    "BMS": ("U0111", "U0412"),     # battery energy control module "A"
    "ESC": ("U0121", "U0415"),     # anti-lock brake system (ABS) control module
    "APS": ("U1100", "U1400"),     # manufacturer-specific: accelerator pedal module
}
#: senders whose loss or bad data makes the HCU plan without the ISG: their DTCs light the lamp
WARNING_PEERS = ("EMS", "MCU", "BMS")
FTB_INVALID_SERIAL_DATA = 0x81
FTB_SIGNAL_INVALID = 0x86
FTB_MISSING_MESSAGE = 0x87
FTB_BELOW_RANGE = 0x84
FTB_ABOVE_RANGE = 0x85
FTB_NONE = 0x00


def parse_code(text: str, ftb: int = 0) -> int:
    """'U0111' (and an FTB) -> the 3-byte DTC number, e.g. 0xC11187 for U0111-87."""
    system = "PCBU".index(text[0].upper())
    return (system << 22) | (int(text[1], 16) << 20) | (int(text[2:5], 16) << 8) | ftb


def format_dtc(number: int) -> str:
    """0xC11187 -> 'U0111-87' (udsoncan's Dtc.id_iso layout)."""
    return "%c%i%03X-%02X" % ("PCBU"[number >> 22], (number >> 20) & 3, (number >> 8) & 0xFFF, number & 0xFF)


def parse_dtc(text: str) -> int:
    """'U0111-87' or 'U0111' (FTB 00) -> the DTC number; ValueError naming the problem."""
    code, _, ftb = text.strip().partition("-")
    try:
        if len(code) != 5 or code[0].upper() not in "PCBU" or code[1] not in "0123":
            raise ValueError
        return parse_code(code, int(ftb or "0", 16))
    except ValueError:
        raise ValueError(f"{text!r} is not a DTC (like U0111-87 or P0A7D)") from None


def status_words(status: int) -> list[str]:
    return [name for bit, name in STATUS_NAMES.items() if status & bit]


@dataclass(frozen=True)
class DtcDefinition:
    number: int
    monitor: str            # the key a monitor reports under
    text: str
    debounce: Debounce | None
    warning: bool           # lights the hybrid system warning lamp when confirmed

    @property
    def name(self) -> str:
        return format_dtc(self.number)


def dtc_table(senders: list[str], settings: HcuDiagnostics | None = None) -> list[DtcDefinition]:
    """The HCU's DTCs for the status senders of the DBC (in DBC order), then the battery's; without
    `settings` (a tester naming DTCs) the debounce is left out."""
    class _NoSettings:
        lost_communication = invalid_data = implausible_data = soc_window = contactor = None

    settings = settings if settings is not None else _NoSettings()
    table = []
    for node in senders:
        if node not in PEER_CODES:
            continue
        lost, invalid = PEER_CODES[node]
        warning = node in WARNING_PEERS
        table += [
            DtcDefinition(parse_code(lost, FTB_MISSING_MESSAGE), f"lost:{node}",
                          f"lost communication with {node} (a status message missing)", settings.lost_communication, warning),
            DtcDefinition(parse_code(invalid, FTB_INVALID_SERIAL_DATA), f"e2e:{node}",
                          f"invalid data from {node}: E2E error (CRC, alive counter or length)", settings.invalid_data, warning),
            DtcDefinition(parse_code(invalid, FTB_SIGNAL_INVALID), f"range:{node}",
                          f"invalid data from {node}: a signal outside its DBC range", settings.implausible_data, warning),
        ]
    table += [
        DtcDefinition(parse_code("P0A7D", FTB_BELOW_RANGE), "soc:low",
                      "hybrid battery SoC at or below the BMS's hard minimum", settings.soc_window, True),
        DtcDefinition(parse_code("P0A7D", FTB_ABOVE_RANGE), "soc:high",
                      "hybrid battery SoC at or above the BMS's hard maximum (J2012 has no generic 'SoC high' code)",
                      settings.soc_window, True),
        DtcDefinition(parse_code("P0AA2", FTB_NONE), "contactor",
                      "hybrid battery contactor open while the HCU requests it closed (J2012: positive contactor stuck open)", settings.contactor, True),
    ]
    return table


class _Entry:
    __slots__ = ("status", "counter", "failed_cycles", "aging", "completed", "failed")

    def __init__(self, status: int = INITIAL_STATUS):
        self.status = status
        self.counter = 0           # debounce counter: +fail_cycles = failed, -pass_cycles = passed
        self.failed_cycles = 0     # operation cycles with testFailed, towards confirmation
        self.aging = 0             # operation cycles completed without a failure since confirmation
        self.completed = False     # this operation cycle: a debounced result was reached
        self.failed = False        # this operation cycle: testFailed was reached


class FaultMemory:
    """The status of every DTC; `report` once per HCU cycle per monitor, `changed` for the file."""

    PERSISTENT = ("status", "failed_cycles", "aging")

    def __init__(self, table: list[DtcDefinition], settings: HcuDiagnostics):
        self.table = table
        self.confirm_cycles = int(settings.confirm_cycles)
        self.aging_cycles = int(settings.aging_cycles)
        self.entries = {d.number: _Entry() for d in table}
        # monitor -> (definition, entry, +fail_cycles, -pass_cycles): what `report` needs, looked up once
        self.slots = {d.monitor: (d, self.entries[d.number], d.debounce.fail_cycles, -d.debounce.pass_cycles)
                      for d in table if d.debounce is not None}
        self.operation_cycle = 0
        self.changed = True                  # something the memory file must keep has changed
        self.resets = 0                      # moves whenever debounce counters are set back

    # --- operation cycles and persistence ------------------------------------------------------
    def start_operation_cycle(self) -> None:
        """A new operation cycle (an HCU start): the previous one ends here (D.2 rules)."""
        for definition in self.table:
            e = self.entries[definition.number]
            if e.completed and not e.failed:
                e.status &= ~PENDING
                e.status &= ~WARNING_INDICATOR
                if e.status & CONFIRMED:
                    e.aging += 1
                    if e.aging >= self.aging_cycles:
                        e.status &= ~CONFIRMED
                        e.aging = e.failed_cycles = 0
            e.status &= ~TEST_FAILED_THIS_CYCLE
            e.status |= NOT_COMPLETED_THIS_CYCLE
            e.completed = e.failed = False
            e.counter = 0
        self.operation_cycle += 1
        self.changed = True
        self.resets += 1

    def snapshot(self) -> dict:
        """What the memory file keeps: per DTC its status byte and its confirmation/aging counts."""
        return {"operation_cycle": self.operation_cycle,
                "dtcs": {format_dtc(n): {"status": e.status, "failed_cycles": e.failed_cycles, "aging": e.aging,
                                         "completed": e.completed, "failed": e.failed}
                         for n, e in self.entries.items()}}

    def restore(self, snapshot: dict) -> None:
        """Take the state of a snapshot (unknown DTCs in it are ignored: a changed table)."""
        self.operation_cycle = int(snapshot.get("operation_cycle", 0))
        for name, saved in snapshot.get("dtcs", {}).items():
            try:
                entry = self.entries.get(parse_dtc(name))
            except ValueError:
                continue
            if entry is None:
                continue
            entry.status = int(saved["status"]) & 0xFF
            entry.failed_cycles = int(saved.get("failed_cycles", 0))
            entry.aging = int(saved.get("aging", 0))
            entry.completed = bool(saved.get("completed", False))
            entry.failed = bool(saved.get("failed", False))
        self.changed = True
        self.resets += 1

    # --- monitors ------------------------------------------------------------------------------
    def report(self, monitor: str, failed: bool) -> bool:
        """One HCU cycle's test result of `monitor`: failed (True) or passed (False). True when the
        debounce counter is saturated that way: the same result again would change nothing (until
        `resets` moves)."""
        slot = self.slots.get(monitor)
        if slot is None:
            return True
        definition, e, fail_at, pass_at = slot
        if failed:
            if e.counter == fail_at:
                return True                 # saturated: its status bits already say failed
            e.counter = max(e.counter, 0) + 1                # jump to zero from the passed side
            if e.counter >= fail_at:
                e.counter = int(fail_at)
                self._failed(definition, e)
                return True
        else:
            if e.counter == pass_at:
                return True                 # saturated: its status bits already say passed
            e.counter = min(e.counter, 0) - 1
            if e.counter <= pass_at:
                e.counter = int(pass_at)
                self._passed(e)
                return True
        return False

    def _failed(self, definition: DtcDefinition, e: _Entry) -> None:
        before = e.status
        first_this_cycle = not e.failed
        e.status |= TEST_FAILED | TEST_FAILED_THIS_CYCLE | PENDING | FAILED_SINCE_CLEAR
        e.status &= ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        e.completed = e.failed = True
        if first_this_cycle:
            e.failed_cycles += 1
        if e.failed_cycles >= self.confirm_cycles:
            e.status |= CONFIRMED
            e.aging = 0
            if definition.warning:
                e.status |= WARNING_INDICATOR
        if e.status != before or first_this_cycle:
            self.changed = True

    def _passed(self, e: _Entry) -> None:
        before = e.status
        e.status &= ~(TEST_FAILED | NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        e.completed = True
        if e.status != before:
            self.changed = True

    # --- the tester's view ---------------------------------------------------------------------
    def clear(self, group: int = 0xFFFFFF) -> None:
        """ClearDiagnosticInformation: every DTC of `group` (0xFFFFFF: all) back to its initial status."""
        for number, e in self.entries.items():
            if group in (0xFFFFFF, number):
                fresh = _Entry()
                e.status, e.counter, e.failed_cycles, e.aging = fresh.status, 0, 0, 0
                e.completed = e.failed = False
        self.changed = True
        self.resets += 1

    def knows(self, number: int) -> bool:
        return number in self.entries

    def status_of(self, number: int) -> int:
        return self.entries[number].status

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(DTC, status) of every DTC whose status has a bit of `mask` set, in table order."""
        return [(d.number, self.entries[d.number].status) for d in self.table
                if self.entries[d.number].status & mask & AVAILABILITY_MASK]

    def supported(self) -> list[tuple[int, int]]:
        return [(d.number, self.entries[d.number].status) for d in self.table]
