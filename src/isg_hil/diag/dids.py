"""The HCU's data identifiers (DIDs), each with the udsoncan codec that both the server and a
tester use, so a value is laid out in one place.

Standard DIDs (ISO 14229-1 C.1): F190 VIN (17 ASCII), F195 system supplier software version
(16 ASCII, space padded), F186 active diagnostic session. The HCU's own live data (0x01xx):

| DID  | value                          | bytes | scaling                                     |
|------|--------------------------------|-------|---------------------------------------------|
| 0100 | battery SoC the HCU works with | 2     | 0.01 % per bit                              |
| 0101 | engine mode commanded          | 1     | 0 STOP, 1 TORQUE, 2 SPEED, 3 FUEL_CUT (DBC) |
| 0102 | ISG mode commanded             | 1     | 0 OFF, 1 TORQUE, 2 REGEN, 3 CRANK (DBC)     |
| 0103 | torque split strategy          | 1     | 0 rule (eq. 9-12), 1 ECMS                   |
| 0104 | degraded-mode flags            | 2     | bit per peer timed out (`PEER_BITS`), bit 14 waiting for peers, bit 15 ISG inhibited |
| 0105 | HCU cycles since start         | 4     | count                                       |
"""

from __future__ import annotations

import struct

import udsoncan

VIN, SOFTWARE_VERSION, ACTIVE_SESSION = 0xF190, 0xF195, 0xF186
SOC, ENGINE_MODE, ISG_MODE, STRATEGY, DEGRADED, CYCLES = 0x0100, 0x0101, 0x0102, 0x0103, 0x0104, 0x0105
STRATEGIES = ("rule", "ecms")
PEER_BITS = ("EMS", "MCU", "TCU", "BMS", "ESC", "APS", "GSL")
WAITING_FOR_PEERS, ISG_INHIBITED = 1 << 14, 1 << 15
SOFTWARE_VERSION_LENGTH = 16


class Scaled(udsoncan.DidCodec):
    """An unsigned big-endian integer times a resolution."""

    def __init__(self, packstr: str, resolution: float):
        super().__init__(packstr)
        self.resolution = resolution

    def encode(self, value: float) -> bytes:
        top = (1 << (8 * struct.calcsize(self.packstr))) - 1
        return struct.pack(self.packstr, max(0, min(top, round(value / self.resolution))))

    def decode(self, payload: bytes) -> float:
        return struct.unpack(self.packstr, payload)[0] * self.resolution

    def __len__(self) -> int:
        return struct.calcsize(self.packstr)


class Padded(udsoncan.AsciiCodec):
    """ASCII of a fixed length, space padded (decoded without the padding)."""

    def encode(self, value: str) -> bytes:
        return super().encode(value[:self.string_len].ljust(self.string_len))

    def decode(self, payload: bytes) -> str:
        return super().decode(payload).rstrip()


class Unsigned(udsoncan.DidCodec):
    def encode(self, value: int) -> bytes:
        return struct.pack(self.packstr, int(value))

    def decode(self, payload: bytes) -> int:
        return struct.unpack(self.packstr, payload)[0]


CODECS: dict[int, udsoncan.DidCodec] = {
    VIN: udsoncan.AsciiCodec(17),
    SOFTWARE_VERSION: Padded(SOFTWARE_VERSION_LENGTH),
    ACTIVE_SESSION: Unsigned(">B"),
    SOC: Scaled(">H", 0.0001),              # as a fraction: 0.0001 = 0.01 %
    ENGINE_MODE: Unsigned(">B"),
    ISG_MODE: Unsigned(">B"),
    STRATEGY: Unsigned(">B"),
    DEGRADED: Unsigned(">H"),
    CYCLES: Unsigned(">I"),
}
NAMES = {VIN: "VIN", SOFTWARE_VERSION: "software version", ACTIVE_SESSION: "active session", SOC: "SoC",
         ENGINE_MODE: "engine mode", ISG_MODE: "ISG mode", STRATEGY: "strategy", DEGRADED: "degraded-mode flags",
         CYCLES: "HCU cycles"}


def parse_did(text: str) -> int:
    """'F190', '0xF190' or a name of `NAMES` -> the DID; ValueError naming the problem."""
    by_name = {n.lower().replace(" ", "-"): d for d, n in NAMES.items()}
    key = text.strip().lower()
    if key in by_name:
        return by_name[key]
    try:
        value = int(key, 16)
    except ValueError:
        value = -1
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"{text!r} is not a DID (4 hex digits like F190, or one of {', '.join(sorted(by_name))})")
    return value
