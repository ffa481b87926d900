"""The plain HCU's diagnostics, written from the DBC and harness/requirements.toml alone: a UDS server
(ISO 14229-1) on ISO-TP (ISO 15765-2) and a fault memory that survives a killed process.

Public libraries only: can-isotp's `TransportLayerLogic` does the transport without threads (the HCU
hands it the frames of the diagnostic IDs from its one bus read per cycle), udsoncan's `Request` and
`Response` parse and build the payloads; this file holds only the server's own logic:

- 0x10 DiagnosticSessionControl: 0x01 default, 0x03 extended; S3 5 s of wall time without a
  request ends the extended session (ISO 14229-2);
- 0x3E TesterPresent (suppressPosRspMsgIndicationBit honoured);
- 0x22 ReadDataByIdentifier: F186 active session; unsupported DIDs left out, none supported 0x31;
- 0x19 0x02 reportDTCByStatusMask; 0x14 ClearDiagnosticInformation (all groups);
- any other service 0x11, a wrong length 0x13.

DTCs: per monitored status message, lost communication (no frame at all) and invalid data (frames
failing E2E); a failure that lasts its debounce time sets testFailed, pendingDTC and confirmedDTC at
once. Each start of the process is a new operation cycle (testFailedThisOperationCycle cleared,
pending and confirmed kept). The memory is a JSON file (`ISG_HIL_HCU_MEMORY`, none: RAM only),
replaced atomically at every change, so a SIGKILL loses nothing.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import deque
from pathlib import Path

import can
import isotp
from udsoncan import Request, Response, services

TEST_FAILED, FAILED_THIS_CYCLE, PENDING, CONFIRMED = 0x01, 0x02, 0x04, 0x08
NOT_COMPLETED_SINCE_CLEAR, FAILED_SINCE_CLEAR, NOT_COMPLETED_THIS_CYCLE = 0x10, 0x20, 0x40
AVAILABILITY = 0x7F
# (monitor, message) -> ISO 14229-1 DTC (SAE J2012 code U0xxx in the top two bytes, failure type byte last)
DTCS = {("lost", "EMS_Status"): 0xC10087, ("lost", "MCU_Status"): 0xC11087, ("lost", "TCU_Status"): 0xC10187,
        ("lost", "BMS_Status"): 0xC11187, ("invalid", "EMS_Status"): 0xC40181, ("invalid", "MCU_Status"): 0xC41181,
        ("invalid", "TCU_Status"): 0xC40281, ("invalid", "BMS_Status"): 0xC41281}
DEBOUNCE_S = {"lost": 0.10, "invalid": 0.05}     # simulated seconds of failure before the DTC sets
S3_S, P2_MS, P2_STAR_MS = 5.0, 50, 5000
ACTIVE_SESSION = 0xF186
ISOTP = {"stmin": 0, "blocksize": 0, "tx_padding": 0xCC, "tx_data_min_length": 8, "tx_data_length": 8,
         "blocking_send": False, "logger_name": "plain-hcu.isotp"}
logging.getLogger(ISOTP["logger_name"]).setLevel(logging.CRITICAL)


class FaultMemory:
    """DTC -> status byte, kept in `path` (None: RAM only)."""

    def __init__(self, path: Path | None):
        self.path = path
        self.status: dict[int, int] = {}
        if path is not None and path.exists():
            self.status = {int(k): v for k, v in json.loads(path.read_text()).items()}
        for dtc, s in self.status.items():                   # a start is a new operation cycle
            self.status[dtc] = (s & ~FAILED_THIS_CYCLE) | NOT_COMPLETED_THIS_CYCLE
        self._save()

    def failed(self, dtc: int) -> None:
        before = self.status.get(dtc, NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        now = (before | TEST_FAILED | FAILED_THIS_CYCLE | PENDING | CONFIRMED | FAILED_SINCE_CLEAR) & ~(
            NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_CYCLE)
        self._set(dtc, now)

    def passed(self, dtc: int) -> None:
        if dtc in self.status:
            self._set(dtc, self.status[dtc] & ~(TEST_FAILED | NOT_COMPLETED_THIS_CYCLE))

    def clear(self) -> None:
        self.status = {}
        self._save()

    def _set(self, dtc: int, status: int) -> None:
        if self.status.get(dtc) != status:
            self.status[dtc] = status
            self._save()

    def _save(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({str(k): v for k, v in self.status.items()}))
        os.replace(tmp, self.path)


class Monitors:
    """Debounces each monitor's failure over simulated time and reports the result to the memory."""

    def __init__(self, memory: FaultMemory):
        self.memory = memory
        self.failing_since: dict[tuple[str, str], float] = {}
        self.reported: dict[tuple[str, str], bool] = {}

    def report(self, key: tuple[str, str], failing: bool, now: float) -> None:
        if key not in DTCS:
            return
        if not failing:
            self.failing_since.pop(key, None)
            if self.reported.get(key, True):
                self.memory.passed(DTCS[key])
                self.reported[key] = False
            return
        since = self.failing_since.setdefault(key, now)
        if now - since >= DEBOUNCE_S[key[0]] and not self.reported.get(key):
            self.memory.failed(DTCS[key])
            self.reported[key] = True

    def restart(self) -> None:
        """After 0x14: every monitor debounces afresh."""
        self.failing_since.clear()
        self.reported.clear()


class UdsServer:
    """The request ID, the functional ID and the response ID come from the DBC's diagnostic messages."""

    def __init__(self, request_id: int, functional_id: int | None, response_id: int, send, memory: FaultMemory,
                 monitors: Monitors):
        self.memory, self.monitors, self.send_frame = memory, monitors, send
        self.session, self.last_request = 1, time.monotonic()
        self.queues: dict[int, deque] = {}
        self.layers = [self._layer(request_id, response_id)]
        if functional_id is not None:
            self.layers.append(self._layer(functional_id, response_id))
        self.ids = set(self.queues)

    def _layer(self, rxid: int, txid: int) -> isotp.TransportLayerLogic:
        queue = self.queues.setdefault(rxid, deque())
        return isotp.TransportLayerLogic(rxfn=lambda timeout: queue.popleft() if queue else None, txfn=self._tx,
                                         address=isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=rxid, txid=txid),
                                         params=ISOTP)

    def on_frame(self, msg: can.Message) -> None:
        self.queues[msg.arbitration_id].append(isotp.CanMessage(arbitration_id=msg.arbitration_id, dlc=msg.dlc,
                                                                data=bytes(msg.data)))

    def cycle(self) -> None:
        """Run the transport, answer every complete request, and keep S3."""
        if self.session != 1 and time.monotonic() - self.last_request > S3_S:
            self.session = 1
        for layer in self.layers:
            layer.process()
            while (payload := layer.recv()) is not None:
                self.last_request = time.monotonic()
                answer = self.answer(bytes(payload))
                if answer is not None:
                    self.layers[0].send(answer)
                    self.layers[0].process(do_rx=False)

    def answer(self, payload: bytes) -> bytes | None:
        request = Request.from_payload(payload)
        service = request.service
        if service is None:
            return bytes([0x7F, payload[0], Response.Code.ServiceNotSupported])
        handler = {services.DiagnosticSessionControl: self._session, services.TesterPresent: self._tester_present,
                   services.ReadDataByIdentifier: self._read, services.ReadDTCInformation: self._read_dtcs,
                   services.ClearDiagnosticInformation: self._clear}.get(service)
        if handler is None:
            return bytes([0x7F, payload[0], Response.Code.ServiceNotSupported])
        code, data = handler(request, payload)
        if code != Response.Code.PositiveResponse:
            return Response(service, code).get_payload()
        return None if request.suppress_positive_response else Response(service, code, data=data).get_payload()

    def _session(self, request, payload):
        if len(payload) != 2:
            return Response.Code.IncorrectMessageLengthOrInvalidFormat, b""
        if request.subfunction not in (1, 3):
            return Response.Code.SubFunctionNotSupported, b""
        self.session = request.subfunction
        return Response.Code.PositiveResponse, bytes([request.subfunction]) + P2_MS.to_bytes(2, "big") + (
            P2_STAR_MS // 10).to_bytes(2, "big")

    def _tester_present(self, request, payload):
        if len(payload) != 2:
            return Response.Code.IncorrectMessageLengthOrInvalidFormat, b""
        return Response.Code.PositiveResponse, b"\x00"

    def _read(self, request, payload):
        dids = payload[1:]
        if not dids or len(dids) % 2:
            return Response.Code.IncorrectMessageLengthOrInvalidFormat, b""
        out = b""
        for i in range(0, len(dids), 2):
            if int.from_bytes(dids[i:i + 2], "big") == ACTIVE_SESSION:
                out += dids[i:i + 2] + bytes([self.session])
        return (Response.Code.PositiveResponse, out) if out else (Response.Code.RequestOutOfRange, b"")

    def _read_dtcs(self, request, payload):
        if request.subfunction != 0x02:
            return Response.Code.SubFunctionNotSupported, b""
        if len(payload) != 3:
            return Response.Code.IncorrectMessageLengthOrInvalidFormat, b""
        mask = payload[2]
        records = b"".join(dtc.to_bytes(3, "big") + bytes([s & AVAILABILITY])
                           for dtc, s in sorted(self.memory.status.items()) if s & mask & AVAILABILITY)
        return Response.Code.PositiveResponse, bytes([0x02, AVAILABILITY]) + records

    def _clear(self, request, payload):
        if len(payload) != 4:
            return Response.Code.IncorrectMessageLengthOrInvalidFormat, b""
        if payload[1:] != b"\xff\xff\xff":
            return Response.Code.RequestOutOfRange, b""
        self.memory.clear()
        self.monitors.restart()
        return Response.Code.PositiveResponse, b""

    def _tx(self, frame: isotp.CanMessage) -> None:
        self.send_frame(can.Message(arbitration_id=frame.arbitration_id, data=bytes(frame.data), is_extended_id=False))
