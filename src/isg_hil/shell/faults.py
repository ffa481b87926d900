"""The fault injector: sits in the plant bench between its ECUs and the HCU and breaks things on request.

Faults on the frames the bench sends to the HCU (the HCU must detect them):

- ``drop``: the message is not sent (a silent ECU);
- ``delay``: each frame leaves `delay_s` of simulated time late;
- ``bad_crc``: the E2E CRC byte is wrong;
- ``frozen_counter``: the alive counter stays at its last value (the CRC is recomputed, so only
  the counter is wrong);
- ``out_of_range``: `signal` carries `value` (physical DBC units) beyond its DBC range, with a
  valid CRC and counter (an implausible value, not a transmission error);
- ``wrong_length``: the frame is sent with `length` bytes;
- ``flood``: `rate` frames per wall second with IDs the DBC does not know, from 0x010 upwards
  (higher priority than every DBC message on a real bus);
- ``disconnect``: the bench's link to the HCU is cut both ways: no status frames out, no HCU
  frames in (the plant-side ECUs must detect it and go to their safe state).

And faults of the plant itself: ``contactor_open``: the BMS opens its main contactor on an
internal fault, whatever the HCU requests; ``bench_pause``: the bench itself freezes once for
`pause_s` of wall time, as a stall of the host would freeze it (it proves that the harness calls
such a run inconclusive instead of blaming the HCU).

Each fault is switched on by the test and off again by it, or after `frames` affected frames,
or on a schedule of simulated times (`FaultSchedule`: a harness scenario's `faults`, or
`isg-hil run --fault drop:BMS_Status@20-25`).
The injector records when each fault was on (simulated time) and how many frames it touched;
the bench reports that in its summary.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

from isg_hil.bus.e2e import COUNTER_MODULO
from isg_hil.errors import UserError

if TYPE_CHECKING:
    import can

    from isg_hil.bus.codec import BusContract

FRAME_FAULTS = ("drop", "delay", "bad_crc", "frozen_counter", "out_of_range", "wrong_length")
BUS_FAULTS = ("flood", "disconnect")
PLANT_FAULTS = ("contactor_open", "bench_pause")
KINDS = FRAME_FAULTS + BUS_FAULTS + PLANT_FAULTS
FLOOD_FIRST_ID = 0x010


class FaultError(ValueError, UserError):
    """A fault that cannot be injected as asked (one-line message)."""


@dataclass
class Fault:
    kind: str
    message: str | None = None     # the DBC message a frame fault applies to
    frames: int | None = None      # switch off by itself after this many affected frames
    delay_s: float = 0.0           # delay: simulated seconds
    signal: str | None = None      # out_of_range: the signal and its physical value
    value: float = 0.0
    length: int = 0                # wrong_length: bytes
    rate: float = 2000.0           # flood: frames per wall second
    pause_s: float = 0.0           # bench_pause: wall seconds

    def describe(self) -> str:
        parts = [self.kind] + ([self.message] if self.message else [])
        if self.kind == "delay":
            parts.append(f"{self.delay_s * 1000:g} ms")
        elif self.kind == "out_of_range":
            parts.append(f"{self.signal}={self.value:g}")
        elif self.kind == "wrong_length":
            parts.append(f"{self.length} bytes")
        elif self.kind == "flood":
            parts.append(f"{self.rate:g} frames/s")
        elif self.kind == "bench_pause":
            parts.append(f"{self.pause_s * 1000:g} ms")
        if self.frames is not None:
            parts.append(f"for {self.frames} frames")
        return " ".join(parts)

    def check(self, contract: BusContract) -> "Fault":
        """Validate against the bus contract; raise FaultError naming the problem."""
        if self.kind not in KINDS:
            raise FaultError(f"unknown fault '{self.kind}' (known: {', '.join(KINDS)})")
        if self.kind in FRAME_FAULTS:
            codec = contract.by_name.get(self.message or "")
            if codec is None or codec.sender == "HCU":
                names = ", ".join(c.name for c in contract.status)
                raise FaultError(f"fault {self.kind}: message must be one the bench sends ({names}), got {self.message!r}")
            if self.kind == "out_of_range":
                sig = next((s for s in codec.message.signals if s.name == self.signal), None)
                if sig is None:
                    raise FaultError(f"fault out_of_range: {self.message} has no signal {self.signal!r}")
                if sig.minimum <= self.value <= sig.maximum:
                    raise FaultError(f"fault out_of_range: {self.value:g} lies inside {self.signal}'s range "
                                     f"[{sig.minimum:g}, {sig.maximum:g}]")
            if self.kind == "wrong_length" and (not 0 <= self.length <= 8 or self.length == codec.length):
                raise FaultError(f"fault wrong_length: length must be 0..8 and not {codec.length}, got {self.length}")
            if self.kind == "delay" and not self.delay_s > 0:
                raise FaultError(f"fault delay: delay_s must be > 0, got {self.delay_s:g}")
        if self.kind == "bench_pause" and not 0 < self.pause_s <= 10:
            raise FaultError(f"fault bench_pause: pause_s must be in (0, 10] s, got {self.pause_s:g}")
        if self.kind == "flood" and not 0 < self.rate <= 50000:
            raise FaultError(f"fault flood: rate must be in (0, 50000] frames/s, got {self.rate:g}")
        if self.frames is not None and self.frames < 1:
            raise FaultError(f"fault {self.kind}: frames must be >= 1, got {self.frames}")
        return self


@dataclass(frozen=True)
class ScheduledFault:
    fault: Fault
    from_s: float
    to_s: float | None


def parse_fault_spec(text: str) -> ScheduledFault:
    """'KIND[:MESSAGE]@FROM[-TO]' (simulated seconds), e.g. 'drop:BMS_Status@20-25' or
    'contactor_open@1'; FaultError naming the problem (the message is checked against the DBC
    when the fault is switched on)."""
    what, sep, when = text.partition("@")
    kind, _, message = what.partition(":")
    start, dash, end = when.partition("-")
    try:
        from_s = float(start)
        to_s = float(end) if dash else None
    except ValueError:
        from_s = -1.0
        to_s = None
    if not sep or from_s < 0 or (to_s is not None and not to_s > from_s):
        raise FaultError(f"--fault {text!r}: expected KIND[:MESSAGE]@FROM[-TO] in simulated seconds, "
                         "e.g. drop:BMS_Status@20-25")
    if kind not in KINDS:
        raise FaultError(f"--fault {text!r}: unknown fault '{kind}' (known: {', '.join(KINDS)})")
    return ScheduledFault(Fault(kind, message or None), from_s, to_s)


class FaultSchedule:
    """Switches scheduled faults on and off at their simulated times (call `poll` every cycle)."""

    def __init__(self, injector: "FaultInjector", faults, first_id: int = 1_000_000):
        self.injector = injector
        self.pending = list(enumerate(faults, start=first_id))
        self.scheduled_on: dict[int, float | None] = {}

    def poll(self, t: float) -> None:
        for fault_id, sched in list(self.pending):
            if t >= sched.from_s:
                self.pending.remove((fault_id, sched))
                self.injector.on(fault_id, sched.fault, t)
                self.scheduled_on[fault_id] = sched.to_s
        for fault_id, to_s in list(self.scheduled_on.items()):
            if to_s is not None and t >= to_s:
                self.injector.off(fault_id, t)
                del self.scheduled_on[fault_id]


@dataclass
class ActiveFault:
    fault_id: int
    fault: Fault
    on_s: float
    off_s: float | None = None
    affected: int = 0
    frozen_counter: int | None = None
    record: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"id": self.fault_id, **{k: v for k, v in asdict(self.fault).items() if v not in (None, 0, 0.0)
                                        or k == "kind"},
                "description": self.fault.describe(), "on_s": round(self.on_s, 4),
                "off_s": None if self.off_s is None else round(self.off_s, 4), "frames_affected": self.affected}


class FaultInjector:
    """Called by the plant bench for every frame it sends or receives, and at each of its events
    (every plant step while `acts_per_step`)."""

    def __init__(self, contract: BusContract, time_scale: float):
        self.contract = contract
        self.time_scale = time_scale
        self.active: dict[int, ActiveFault] = {}
        self.history: list[ActiveFault] = []
        self.by_message: dict[int, list[ActiveFault]] = {}
        self.delayed: deque[tuple[float, can.Message]] = deque()
        self.flood_credit = 0.0
        self.flood_rng = random.Random(0)
        self.disconnected = 0
        self.flooding = 0
        self.contactor_open = 0
        self.pause_due_s = 0.0                      # bench_pause: the bench sleeps this long at its next step
        self.switched_off: list[ActiveFault] = []   # faults that ended by themselves, to report

    # --- switching -----------------------------------------------------------------------------
    def on(self, fault_id: int, fault: Fault, t: float) -> ActiveFault:
        fault.check(self.contract)
        active = ActiveFault(fault_id, fault, t)
        self.active[fault_id] = active
        self.history.append(active)
        if fault.kind in FRAME_FAULTS:
            frame_id = self.contract.by_name[fault.message].frame_id
            self.by_message.setdefault(frame_id, []).append(active)
        elif fault.kind == "disconnect":
            self.disconnected += 1
        elif fault.kind == "flood":
            self.flooding += 1
        elif fault.kind == "contactor_open":
            self.contactor_open += 1
        elif fault.kind == "bench_pause":
            self.pause_due_s += fault.pause_s
        return active

    def off(self, fault_id: int, t: float) -> ActiveFault | None:
        active = self.active.pop(fault_id, None)
        if active is None:
            return None
        active.off_s = t
        kind = active.fault.kind
        if kind in FRAME_FAULTS:
            frame_id = self.contract.by_name[active.fault.message].frame_id
            self.by_message[frame_id].remove(active)
            if not self.by_message[frame_id]:
                del self.by_message[frame_id]
        elif kind == "disconnect":
            self.disconnected -= 1
        elif kind == "flood":
            self.flooding -= 1
        elif kind == "contactor_open":
            self.contactor_open -= 1
        return active

    def _count(self, active: ActiveFault, t: float) -> None:
        active.affected += 1
        if active.fault.frames is not None and active.affected >= active.fault.frames:
            self.off(active.fault_id, t)
            self.switched_off.append(active)

    # --- the frame paths -----------------------------------------------------------------------
    def outgoing(self, msg: can.Message, t: float) -> can.Message | None:
        """The frame to send instead of `msg` (None: send nothing now)."""
        if self.disconnected:
            return None
        faults = self.by_message.get(msg.arbitration_id)
        if not faults:
            return msg
        codec = self.contract.by_id[msg.arbitration_id]
        for active in list(faults):
            kind, fault = active.fault.kind, active.fault
            self._count(active, t)
            if kind == "drop":
                return None
            if kind == "delay":
                self.delayed.append((t + fault.delay_s, msg))
                return None
            data = bytearray(msg.data)
            if kind == "bad_crc":
                data[0] ^= 0xFF
            elif kind == "frozen_counter":
                if active.frozen_counter is None:
                    active.frozen_counter = (codec.counter(bytes(data)) - 1) % COUNTER_MODULO
                data[1] = (data[1] & 0xF0) | active.frozen_counter
                data[0] = codec.crc(data)
            elif kind == "out_of_range":
                values = codec.message.decode(bytes(data), decode_choices=False)
                values[fault.signal] = fault.value
                data = bytearray(codec.message.encode(values, strict=False))
                data[0] = codec.crc(data)
            elif kind == "wrong_length":
                data = (data + bytearray(8))[:fault.length]
            msg = _message(arbitration_id=msg.arbitration_id, data=bytes(data), dlc=len(data),
                           is_extended_id=False, timestamp=msg.timestamp)
        return msg

    def touches(self, frame_id: int) -> bool:
        """Whether `outgoing` may change or hold a frame of `frame_id` now (else it returns it as is)."""
        return bool(self.disconnected) or frame_id in self.by_message

    def incoming_allowed(self) -> bool:
        """False while the HCU is disconnected: its frames do not reach the bench."""
        return not self.disconnected

    def acts_per_step(self) -> bool:
        """Whether `extra_frames` has work at every plant step (frames delayed, a flood on), so that
        the bench must wake for each step instead of only for its frames."""
        return bool(self.delayed) or self.flooding > 0

    def extra_frames(self, t: float, wall_dt: float, now_wall: float) -> list[can.Message]:
        """Frames due this plant step: delayed frames whose time has come, and flood frames."""
        out = []
        while self.delayed and self.delayed[0][0] <= t:
            _, msg = self.delayed.popleft()
            if not self.disconnected:
                out.append(_message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=False,
                                    timestamp=now_wall))
        for active in self.active.values():
            if active.fault.kind != "flood":
                continue
            self.flood_credit += active.fault.rate * wall_dt
            n = int(math.floor(self.flood_credit))
            self.flood_credit -= n
            rng = self.flood_rng
            for _ in range(n):
                frame_id = FLOOD_FIRST_ID + rng.randrange(0x90)       # 0x010..0x09F: unknown to the DBC
                out.append(_message(arbitration_id=frame_id, data=rng.randbytes(8), is_extended_id=False,
                                    timestamp=now_wall))
                active.affected += 1
        return out

    def report(self) -> list[dict]:
        return [a.as_dict() for a in self.history]


def _message(**fields) -> can.Message:
    """A frame; python-can is imported at the first fault that makes one, so that the bench process
    can load python-can without asammdf (`isg_hil.bus.mf4.defer`) after importing this module."""
    import can

    return can.Message(**fields)
