"""Receive supervision of one cyclic message: alive counter, CRC, timeout (AUTOSAR E2E style).

The receiving ECU calls `frame()` for every frame of the message and `tick(dt)` once per its own
cycle of `dt` simulated seconds. A frame counts as fresh when its CRC is right and its counter
moved on; a message that brought no fresh frame for `timeout_cycles` of its own cycle times
(GenMsgCycleTime) is timed out. The receiver then uses its safe state until a fresh frame arrives
again. Time is counted in the receiver's cycles, i.e. in simulated time whatever the time scale:
a killed sender of a 10 ms message is detected at the third 10 ms cycle without a frame.

`unheard` says more narrowly that no frame at all came (valid or not) for the same timeout: a
sender that is silent, as opposed to one whose frames are corrupt (the HCU's diagnostics tell
the two apart: lost communication vs. invalid data).
"""

from __future__ import annotations

from isg_hil.bus.codec import MessageCodec
from isg_hil.bus.e2e import COUNTER_MODULO


class MessageSupervisor:
    def __init__(self, codec: MessageCodec, timeout_cycles: int = 3):
        self.codec = codec
        self.timeout_s = timeout_cycles * codec.cycle_s - 1e-9
        self.last_counter: int | None = None
        self.fresh = False
        self.silent_s = self.timeout_s          # nothing received yet: not valid
        self.ever_valid = False
        self.timed_out = True
        self.timeouts = 0                       # timeout events (valid -> timed out)
        self.crc_errors = 0
        self.counter_errors = 0                 # repeated counter (frozen sender)
        self.lost_frames = 0                    # counter jumps (frames lost in between)
        self.length_errors = 0
        self.range_errors = 0                   # E2E-valid frames with a signal outside its DBC range
        self.heard = False                      # a frame of any kind since the last tick
        self.unheard_s = self.timeout_s         # time without any frame

    def frame(self, payload: bytes) -> bool:
        """Check one received frame; True when it is fresh and may be used."""
        self.heard = True
        if len(payload) != self.codec.length:
            self.length_errors += 1
            return False
        if payload[0] != self.codec.crc(payload):          # `crc_ok` without its length check, done above
            self.crc_errors += 1
            return False
        counter = self.codec.counter(payload)
        if self.last_counter is not None:
            delta = (counter - self.last_counter) % COUNTER_MODULO
            if delta == 0:
                self.counter_errors += 1
                return False
            self.lost_frames += delta - 1
        self.last_counter = counter
        self.fresh = True
        return True

    def implausible(self) -> None:
        """The frame just accepted by `frame()` carried a value outside its range: do not use it."""
        self.fresh = False
        self.range_errors += 1

    def tick(self, dt: float) -> bool:
        """Once per receiver cycle of `dt` s: True while the message is valid (not timed out)."""
        self.unheard_s, self.heard = (0.0 if self.heard else self.unheard_s + dt), False
        if self.fresh:
            self.silent_s, self.fresh = 0.0, False
            self.ever_valid = True
            self.timed_out = False
        else:
            self.silent_s += dt
            if self.silent_s >= self.timeout_s and not self.timed_out:
                self.timed_out = True
                if self.ever_valid:
                    self.timeouts += 1
        return not self.timed_out

    @property
    def unheard(self) -> bool:
        """No frame at all (valid or not) for the timeout."""
        return self.unheard_s >= self.timeout_s

    @property
    def e2e_errors(self) -> int:
        return self.crc_errors + self.counter_errors + self.length_errors
