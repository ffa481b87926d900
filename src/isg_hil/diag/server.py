"""The HCU's UDS server (ISO 14229-1): what each request means, and the answer.

udsoncan parses the request (`Request.from_payload`) and builds the response
(`Response.get_payload`); what is written here is only what the standard leaves to the server:
which services, sessions, DIDs and DTCs this ECU has, and the negative response codes.

Services: DiagnosticSessionControl 0x10 (default 0x01, extended 0x03), ECUReset 0x11 (hard 0x01,
soft 0x03; extended session only, standing vehicle only), ClearDiagnosticInformation 0x14
(all DTCs, or one), ReadDTCInformation 0x19 (0x01 reportNumberOfDTCByStatusMask, 0x02
reportDTCByStatusMask, 0x0A reportSupportedDTC), ReadDataByIdentifier 0x22 (`dids`),
TesterPresent 0x3E (0x00, with suppressPosRspMsgIndicationBit). Negative responses: 0x11
serviceNotSupported, 0x12 subFunctionNotSupported, 0x13 incorrectMessageLengthOrInvalidFormat,
0x22 conditionsNotCorrect, 0x31 requestOutOfRange, 0x72 generalProgrammingFailure (the fault
memory could not be written), 0x78 requestCorrectlyReceived-ResponsePending (a clear whose write
to the memory file takes longer than half of P2), 0x7F serviceNotSupportedInActiveSession. For
functional requests 0x11, 0x12, 0x31 and 0x7F are not sent (ISO 14229-1 7.5).

Timing is the tester's, in wall seconds (`now` of each call): P2 and P2* are sent in the
session response; S3 (no request for `s3_ms` in the extended session) falls back to default.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Callable

import udsoncan
from udsoncan import Request, Response, services

from isg_hil.config import HcuDiagnostics
from isg_hil.diag import dids
from isg_hil.diag.dtc import AVAILABILITY_MASK, FaultMemory

DEFAULT_SESSION, EXTENDED_SESSION = 0x01, 0x03
HARD_RESET, SOFT_RESET = 0x01, 0x03
DTC_FORMAT_ISO14229 = 0x01
ALL_DTCS = 0xFFFFFF
MAX_DIDS_PER_REQUEST = 8
SUPPRESSED_FOR_FUNCTIONAL = (0x11, 0x12, 0x31, 0x7F)
Code = Response.Code


@dataclass
class PendingClear:
    request: Request
    started: float
    done: Callable[[], bool | None]     # True written, False failed, None not yet
    pending_sent_at: float | None = None


@dataclass
class ServerStats:
    requests: int = 0
    positive: int = 0
    negative: dict = field(default_factory=dict)     # NRC -> count
    suppressed: int = 0
    resets: int = 0
    s3_timeouts: int = 0


class UdsServer:
    """`handle(payload, functional, now)` -> the response payloads to send now (zero, one, or a
    0x78 now and the final answer from a later `poll`)."""

    def __init__(self, settings: HcuDiagnostics, memory: FaultMemory, live: Callable[[], dict],
                 clear: Callable[[int], Callable[[], bool | None]], software_version: str):
        self.settings = settings
        self.memory = memory
        self.live = live                       # -> {DID: value} of the live data
        self.clear_memory = clear              # group -> a "written yet?" check
        self.software_version = software_version
        self.session = DEFAULT_SESSION
        self.last_request = 0.0
        self.pending: PendingClear | None = None
        self.reset_requested: int | None = None   # the reset type, once its answer is out
        self.stats = ServerStats()

    # --- timing ------------------------------------------------------------------------------
    def poll(self, now: float) -> list[bytes]:
        """Once per HCU cycle: S3, and a pending clear's answer when it is ready."""
        out = []
        if self.session != DEFAULT_SESSION and now - self.last_request > self.settings.s3_ms / 1000:
            self.session = DEFAULT_SESSION
            self.stats.s3_timeouts += 1
        p = self.pending
        if p is not None:
            state = p.done()
            if state is True:
                out.append(self._positive(p.request, b""))
                self.pending = None
            elif state is False:
                out.append(self._negative(p.request.service, Code.GeneralProgrammingFailure, False))
                self.pending = None
            else:
                since = now - (p.pending_sent_at if p.pending_sent_at is not None else p.started)
                limit = (self.settings.p2_star_ms if p.pending_sent_at is not None else self.settings.p2_ms) / 2000
                if since >= limit:
                    out.append(self._negative(p.request.service, Code.RequestCorrectlyReceived_ResponsePending, False))
                    p.pending_sent_at = now
        return out

    # --- requests ----------------------------------------------------------------------------
    def handle(self, payload: bytes, functional: bool, now: float) -> list[bytes]:
        self.stats.requests += 1
        self.last_request = now
        if not payload:
            return []
        request = Request.from_payload(bytes(payload))
        if request.service is None:
            return self._reply(self._negative_sid(payload[0], Code.ServiceNotSupported, functional))
        if self.pending is not None:           # busy with a clear: ISO 14229-1 NRC 0x21 busyRepeatRequest
            return self._reply(self._negative(request.service, Code.BusyRepeatRequest, functional))
        handler = {
            services.DiagnosticSessionControl: self._session,
            services.TesterPresent: self._tester_present,
            services.ECUReset: self._reset,
            services.ReadDataByIdentifier: self._read_did,
            services.ReadDTCInformation: self._read_dtc,
            services.ClearDiagnosticInformation: self._clear,
        }.get(request.service)
        if handler is None:
            return self._reply(self._negative(request.service, Code.ServiceNotSupported, functional))
        return self._reply(handler(request, payload, functional, now))

    def _reply(self, answer: bytes | None) -> list[bytes]:
        return [] if answer is None else [answer]

    def _session(self, request, payload, functional, now):
        if len(payload) != 2:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        if request.subfunction not in (DEFAULT_SESSION, EXTENDED_SESSION):
            return self._negative(request.service, Code.SubFunctionNotSupported, functional)
        self.session = request.subfunction
        timing = struct.pack(">HH", int(self.settings.p2_ms), int(self.settings.p2_star_ms) // 10)
        return self._positive(request, bytes([request.subfunction]) + timing)

    def _tester_present(self, request, payload, functional, now):
        if len(payload) != 2:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        if request.subfunction != 0x00:
            return self._negative(request.service, Code.SubFunctionNotSupported, functional)
        return self._positive(request, b"\x00")

    def _reset(self, request, payload, functional, now):
        if len(payload) != 2:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        if request.subfunction not in (HARD_RESET, SOFT_RESET):
            return self._negative(request.service, Code.SubFunctionNotSupported, functional)
        if self.session == DEFAULT_SESSION:
            return self._negative(request.service, Code.ServiceNotSupportedInActiveSession, functional)
        if self.live().get("vehicle_moving"):
            return self._negative(request.service, Code.ConditionsNotCorrect, functional)
        self.reset_requested = request.subfunction
        self.stats.resets += 1
        return self._positive(request, bytes([request.subfunction]))

    def _read_did(self, request, payload, functional, now):
        body = payload[1:]
        if not body or len(body) % 2 or len(body) // 2 > MAX_DIDS_PER_REQUEST:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        values = self._did_values()
        data = b""
        for (did,) in struct.iter_unpack(">H", body):
            if did in values:
                data += struct.pack(">H", did) + dids.CODECS[did].encode(values[did])
        if not data:
            return self._negative(request.service, Code.RequestOutOfRange, functional)
        return self._positive(request, data)

    def _did_values(self) -> dict:
        return {dids.VIN: self.settings.vin, dids.SOFTWARE_VERSION: self.software_version,
                dids.ACTIVE_SESSION: self.session, **{k: v for k, v in self.live().items() if isinstance(k, int)}}

    def _read_dtc(self, request, payload, functional, now):
        sub = request.subfunction
        lengths = {0x01: 3, 0x02: 3, 0x0A: 2}
        if sub not in lengths:
            return self._negative(request.service, Code.SubFunctionNotSupported, functional)
        if len(payload) != lengths[sub]:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        head = bytes([sub, AVAILABILITY_MASK])
        if sub == 0x01:
            count = len(self.memory.matching(payload[2]))
            return self._positive(request, head + struct.pack(">BH", DTC_FORMAT_ISO14229, count))
        records = self.memory.matching(payload[2]) if sub == 0x02 else self.memory.supported()
        return self._positive(request, head + b"".join(n.to_bytes(3, "big") + bytes([s]) for n, s in records))

    def _clear(self, request, payload, functional, now):
        if len(payload) != 4:
            return self._negative(request.service, Code.IncorrectMessageLengthOrInvalidFormat, functional)
        group = int.from_bytes(payload[1:4], "big")
        if group != ALL_DTCS and not self.memory.knows(group):
            return self._negative(request.service, Code.RequestOutOfRange, functional)
        self.pending = PendingClear(request, now, self.clear_memory(group))
        return None                           # answered by `poll`: when the memory file has it

    # --- responses ---------------------------------------------------------------------------
    def _positive(self, request: Request, data: bytes) -> bytes | None:
        if request.suppress_positive_response:
            self.stats.suppressed += 1
            return None
        self.stats.positive += 1
        return Response(request.service, Code.PositiveResponse, data).get_payload()

    def _negative(self, service, code: int, functional: bool) -> bytes | None:
        if functional and code in SUPPRESSED_FOR_FUNCTIONAL:
            self.stats.suppressed += 1
            return None
        self.stats.negative[code] = self.stats.negative.get(code, 0) + 1
        return Response(service, code).get_payload()

    def _negative_sid(self, sid: int, code: int, functional: bool) -> bytes | None:
        """A negative response to a service ID udsoncan does not know (no service class to build it)."""
        if functional:
            self.stats.suppressed += 1
            return None
        self.stats.negative[code] = self.stats.negative.get(code, 0) + 1
        return bytes([0x7F, sid, code])


def software_version() -> str:
    from isg_hil import __version__

    return f"isg-hil {__version__}"[:dids.SOFTWARE_VERSION_LENGTH]



