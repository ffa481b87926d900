"""The DBC as the bus contract: which message carries which field, in which unit, protected how.

Nothing about frames is written in Python a second time. A signal maps onto the field of
`VehicleStatus` (frames the plant side sends) or `HcuCommands` (frames the HCU sends) whose name is
the signal's name in snake case (`IsgMotorLimit` -> `isg_motor_limit`), and the DBC unit says how to
convert to the SI unit of that field (`rpm` -> rad/s, `%` -> fraction, ...). Every message has the
E2E profile 2 layout: byte 0 a CRC-8 computed by `cantools.autosar`, bits 8..11 an alive counter;
the message's data ID, cycle time, send offset and safe state are DBC attributes.

Frames are packed and unpacked with integer shifts (every signal is an Intel integer signal,
which the contract checks), each value scaled as its own cantools conversion scales it: cantools'
`Message.encode`/`decode` build dictionaries per frame and cost a real-time loop several times
more. Packing is compiled (`isg_hil.bus.packing`: all the frames a sender sends at one instant
in one call), and so is unpacking (`isg_hil.bus.unpacking`, called by the receive supervision
for a whole batch of frames). `tests/test_bus_contract.py` holds both to cantools' bytes and values.

Diagnostic messages (the `DiagRequest` / `DiagResponse` message attributes, as CANdb++ marks
them) carry ISO 15765-2 frames, not signals: they are kept apart in `BusContract.diagnostics`
(the HCU's physical request and response IDs and the functional request ID) and need neither a
cycle time nor E2E protection.

A DBC that breaks these rules is refused at load with a one-line `ContractError`.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, fields
from pathlib import Path

import cantools

from isg_hil.bus.e2e import Profile2Crc
from isg_hil.bus.packing import FramePacker
from isg_hil.bus.unpacking import SignalTable
from isg_hil.errors import UserError
from isg_hil.signals import HcuCommands, VehicleStatus
from isg_hil.units import KMH, RPM


def default_dbc() -> Path:
    """`$ISG_HIL_DBC`, else the repository's `dbc/isg_hybrid.dbc`, else `./dbc/isg_hybrid.dbc`."""
    env = os.environ.get("ISG_HIL_DBC")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[3] / "dbc" / "isg_hybrid.dbc"
    return repo if repo.is_file() else Path("dbc") / "isg_hybrid.dbc"


#: DBC unit -> factor that turns a physical DBC value into the SI unit of the dataclass field.
UNIT_TO_SI = {
    "": 1.0, "Nm": 1.0, "V": 1.0, "A": 1.0, "g/s": 1.0,
    "rpm": RPM, "km/h": KMH, "%": 0.01, "kW": 1000.0,
}
FIELD_KINDS = {"bool": bool, "int": int, "float": float}


class ContractError(ValueError, UserError):
    """The DBC does not load or does not fit the bus contract (one-line message)."""


@dataclass(frozen=True)
class DiagnosticIds:
    """The CAN IDs of the HCU's UDS channel: physical request and response, functional request."""

    request: int
    response: int
    functional: int | None


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


@dataclass(frozen=True)
class SignalBinding:
    signal: str
    field: str
    to_si: float
    minimum: float
    maximum: float
    kind: type              # bool, int or float: the field's type
    safe_value: float       # the DBC start value, in the field's SI unit


class MessageCodec:
    """Encode one dataclass's fields into one message and back, with E2E protection."""

    def __init__(self, message, bindings: list[SignalBinding]):
        self.message = message
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.sender: str = message.senders[0]
        self.cycle_s: float = message.cycle_time / 1000.0
        # the phase of the cyclic transmission inside its cycle (Vector's GenMsgStartDelayTime, ms)
        self.offset_s: float = float(_attribute(message, "GenMsgStartDelayTime") or 0) / 1000.0
        self.data_id: int = int(message.dbc.attributes["E2EDataID"].value)
        self.hold_last_on_timeout: bool = _attribute(message, "SafeStateOnTimeout") == "HoldLastValid"
        self.bindings = bindings
        self.crc = Profile2Crc(self.data_id, self.length)    # = cantools' compute_profile2_crc, by table
        self.crc_signal = f"{self.name}_CRC"
        self.counter_signal = f"{self.name}_Counter"
        self.layout = [(b, *_intel_layout(message.get_signal_by_name(b.signal))) for b in bindings]
        self._packer = None                 # this message alone, made at the first encode
        self._table = None                  # and its signal table, at the first decode

    def encode(self, source, counter: int) -> bytes:
        """The frame payload for the fields of `source`, with `counter` and its CRC.

        Values are clamped into the DBC range, so an out-of-range value saturates instead of
        wrapping around; the raw value is the signal's own cantools conversion of it. The packing
        itself is `isg_hil.bus.packing` (a `FramePacker` encodes several messages in one call).
        """
        if self._packer is None:
            self._packer = FramePacker([self])
        return self._packer.encode(source, [0], [counter])[0]

    def crc_ok(self, payload: bytes) -> bool:
        return len(payload) == self.length and payload[0] == self.crc(payload)

    @staticmethod
    def counter(payload: bytes) -> int:
        return payload[1] & 0x0F

    def decode_into(self, payload: bytes, target) -> None:
        """Write the frame's signals into the fields of `target` (decoded once, in SI units)."""
        for field, value in self._fields(payload, False):
            setattr(target, field, value)

    def decode_plausible_into(self, payload: bytes, target) -> bool:
        """Like `decode_into`, but only if every signal lies inside its DBC range; False otherwise
        (an implausible frame is used no more than a corrupt one, and `target` is left untouched)."""
        fields = self._fields(payload, True)
        if fields is None:
            return False
        for field, value in fields:
            setattr(target, field, value)
        return True

    def _fields(self, payload: bytes, plausible_only: bool) -> list | None:
        """(field, SI value) of each signal; None when `plausible_only` and a signal lies outside
        its DBC range (`isg_hil.bus.unpacking` decodes)."""
        if self._table is None:
            self._table = SignalTable([self])
        return self._table.decode(0, payload, plausible_only)

    def apply_safe_values(self, target) -> None:
        for b in self.bindings:
            setattr(target, b.field, b.safe_value if b.kind is float else b.kind(round(b.safe_value)))


def _diagnostic_ids(path: Path, messages: list) -> DiagnosticIds | None:
    """The HCU's UDS IDs: the request sent to the HCU by a tester (physical, and functional when
    it is not the HCU's alone: a request with more receivers or none named) and the HCU's response."""
    if not messages:
        return None
    responses = [m for m in messages if _attribute(m, "DiagResponse") == "Yes" and m.senders == ["HCU"]]
    requests = [m for m in messages if _attribute(m, "DiagRequest") == "Yes"]
    physical = [m for m in requests if m.name.startswith("HCU_")]
    functional = [m for m in requests if not m.name.startswith("HCU_")]
    if len(responses) != 1 or len(physical) != 1 or len(functional) > 1:
        raise ContractError(f"{path}: diagnostic messages need one HCU_... request, one response sent by the HCU "
                            f"and at most one functional request; got {', '.join(m.name for m in messages)}")
    return DiagnosticIds(physical[0].frame_id, responses[0].frame_id,
                         functional[0].frame_id if functional else None)


def dbc_with_send_offsets(text: str, offsets_ms: dict[int, int]) -> str:
    """DBC text with these send offsets (frame ID -> GenMsgStartDelayTime in ms) in place of its own."""
    text = re.sub(r'BA_ "GenMsgStartDelayTime" BO_ \d+ \d+;\n', "", text)
    lines = "".join(f'BA_ "GenMsgStartDelayTime" BO_ {frame_id} {ms};\n' for frame_id, ms in offsets_ms.items())
    anchor = 'BA_ "GenMsgCycleTime" BO_'
    if 'BA_DEF_ BO_ "GenMsgStartDelayTime"' not in text or anchor not in text:
        raise ContractError("the DBC defines no GenMsgStartDelayTime attribute or no cycle times")
    return text.replace(anchor, lines + anchor, 1)


def _intel_layout(signal) -> tuple:
    """(conversion, start bit, mask, sign bit or 0) of an Intel integer signal in a little-endian payload."""
    mask = (1 << signal.length) - 1
    return signal.conversion, signal.start, mask, (1 << (signal.length - 1)) if signal.is_signed else 0


def _attribute(message, name: str):
    attr = message.dbc.attributes.get(name) if message.dbc else None
    if attr is None:
        return None
    value = attr.value
    if attr.definition.type_name == "ENUM" and isinstance(value, int):
        return attr.definition.choices[value]
    return value


class BusContract:
    """The loaded DBC: codecs of the HCU's command frames and of the status frames it receives."""

    def __init__(self, path: Path | str | None = None):
        path = Path(path) if path is not None else default_dbc()
        self.path = path
        try:
            self.db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
        except FileNotFoundError:
            raise ContractError(f"{path}: no such DBC file") from None
        except Exception as exc:  # cantools raises several types for malformed files
            first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ContractError(f"{path}: not a valid DBC: {first_line}") from None
        self.commands: list[MessageCodec] = []
        self.status: list[MessageCodec] = []
        status_fields = {f.name: f for f in fields(VehicleStatus)}
        command_fields = {f.name: f for f in fields(HcuCommands)}
        seen: dict[str, str] = {}
        diagnostic = []
        for message in self.db.messages:
            if _attribute(message, "DiagRequest") == "Yes" or _attribute(message, "DiagResponse") == "Yes":
                diagnostic.append(message)
                continue
            is_command = message.senders == ["HCU"]
            codec = self._bind(message, command_fields if is_command else status_fields,
                               "HcuCommands" if is_command else "VehicleStatus", seen)
            (self.commands if is_command else self.status).append(codec)
        missing = (set(status_fields) | set(command_fields)) - set(seen)
        if missing:
            raise ContractError(f"{path}: no signal carries {', '.join(sorted(missing))}")
        self.by_id = {c.frame_id: c for c in self.commands + self.status}
        # the HCU's cycle: the shortest GenMsgCycleTime of its command messages
        self.hcu_cycle_s: float = min(c.cycle_s for c in self.commands) if self.commands else 0.0
        self.by_name = {c.name: c for c in self.commands + self.status}
        self.diagnostics = _diagnostic_ids(path, diagnostic)
        self.diagnostic_names = {m.frame_id: m.name for m in diagnostic}

    def _bind(self, message, field_types: dict, owner: str, seen: dict) -> MessageCodec:
        where = f"{self.path}: message {message.name}"
        if message.is_extended_frame:
            raise ContractError(f"{where}: has an extended (29-bit) frame ID; the bus contract's messages "
                                "use standard 11-bit IDs")
        if len(message.senders) != 1:
            raise ContractError(f"{where}: needs exactly one sender, has {message.senders or 'none'}")
        if not message.cycle_time:
            raise ContractError(f"{where}: no GenMsgCycleTime")
        if _attribute(message, "E2EDataID") is None:
            raise ContractError(f"{where}: no E2EDataID attribute")
        offset = _attribute(message, "GenMsgStartDelayTime") or 0
        if not 0 <= offset < message.cycle_time:
            raise ContractError(f"{where}: GenMsgStartDelayTime {offset} ms is not inside its cycle of "
                                f"{message.cycle_time} ms")
        by_name = {s.name: s for s in message.signals}
        crc, counter = by_name.get(f"{message.name}_CRC"), by_name.get(f"{message.name}_Counter")
        if crc is None or crc.start != 0 or crc.length != 8:
            raise ContractError(f"{where}: needs {message.name}_CRC at bit 0, 8 bits (E2E profile 2 layout)")
        if counter is None or counter.start != 8 or counter.length != 4:
            raise ContractError(f"{where}: needs {message.name}_Counter at bit 8, 4 bits (E2E profile 2 layout)")
        bindings = []
        for s in message.signals:
            if s in (crc, counter):
                continue
            name = _snake(s.name)
            if name not in field_types:
                raise ContractError(f"{where}: signal {s.name} matches no {owner} field ({name})")
            if name in seen:
                raise ContractError(f"{where}: signal {s.name} also carried by {seen[name]}")
            unit = s.unit or ""
            if unit not in UNIT_TO_SI:
                raise ContractError(f"{where}: signal {s.name} has unit '{s.unit}' (known: {', '.join(u for u in UNIT_TO_SI if u)})")
            if s.minimum is None or s.maximum is None:
                raise ContractError(f"{where}: signal {s.name} has no range")
            if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer or s.multiplexer_ids:
                raise ContractError(f"{where}: signal {s.name} must be an Intel (little-endian) integer signal, "
                                    "not multiplexed")
            seen[name] = message.name
            to_si = UNIT_TO_SI[unit]
            raw_start = s.raw_initial if s.raw_initial is not None else 0
            safe = (raw_start * s.conversion.scale + s.conversion.offset) * to_si
            bindings.append(SignalBinding(s.name, name, to_si,
                                          s.minimum, s.maximum, FIELD_KINDS[str(field_types[name].type)], safe))
        return MessageCodec(message, bindings)

    def status_defaults(self) -> VehicleStatus:
        status = VehicleStatus()
        for codec in self.status:
            codec.apply_safe_values(status)
        return status

    def command_defaults(self) -> HcuCommands:
        cmd = HcuCommands()
        for codec in self.commands:
            codec.apply_safe_values(cmd)
        return cmd
