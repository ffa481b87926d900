"""UDS in a trace: the ISO 15765-2 frames of the DBC's diagnostic messages put back together
(can-isotp's receive state machine in listen mode, one per CAN ID) and named by UDS service
(udsoncan's service classes), for `isg-hil trace decode`.

Every diagnostic frame gives its ISO-TP frame type (single, first, consecutive, flow control); the
frame that completes a request or a response gives its service, its sub-function and its bytes.
"""

from __future__ import annotations

import logging
from collections import deque

import isotp
import udsoncan
from udsoncan import services
from udsoncan.BaseService import BaseService

from isg_hil.bus.codec import DiagnosticIds

FRAME_TYPES = {0: "single", 1: "first", 2: "consecutive", 3: "flow control"}
LISTEN = {"listen_mode": True, "max_frame_size": 4095, "rx_consecutive_frame_timeout": 10 ** 9,
          "rx_flowcontrol_timeout": 10 ** 9, "logger_name": "isg-hil.trace.isotp"}
logging.getLogger(LISTEN["logger_name"]).addHandler(logging.NullHandler())   # a stray frame is shown, not logged
logging.getLogger(LISTEN["logger_name"]).propagate = False


class UdsReassembler:
    def __init__(self, ids: DiagnosticIds):
        self.ids = ids
        self.stacks = {}
        self.queues = {}
        for can_id in (ids.request, ids.response, ids.functional):
            if can_id is None:
                continue
            queue: deque = deque()
            self.queues[can_id] = queue
            self.stacks[can_id] = isotp.TransportLayerLogic(
                rxfn=lambda timeout, q=queue: q.popleft() if q else None, txfn=lambda msg: None,
                address=isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=can_id, txid=0x7FF), params=LISTEN,
                error_handler=lambda error: None)

    def handles(self, can_id: int) -> bool:
        return can_id in self.stacks

    def feed(self, can_id: int, data: bytes) -> dict:
        """The decoded fields of one diagnostic frame."""
        fields = {"isotp": FRAME_TYPES.get(data[0] >> 4, "invalid") if data else "empty"}
        self.queues[can_id].append(isotp.CanMessage(arbitration_id=can_id, dlc=len(data), data=bytes(data)))
        stack = self.stacks[can_id]
        stack.process()
        payload = stack.recv()
        if payload is not None:
            fields.update(describe(bytes(payload), response=can_id == self.ids.response))
        return fields


def describe(payload: bytes, response: bool) -> dict:
    """{'uds': 'ReadDTCInformation response', 'sub': ..., 'bytes': ...} of one UDS payload."""
    if not payload:
        return {"uds": "empty"}
    if payload[0] == 0x7F and len(payload) >= 3:
        service = BaseService.from_request_id(payload[1])
        name = service.get_name() if service else f"0x{payload[1]:02X}"
        return {"uds": f"{name} negative response", "nrc": f"0x{payload[2]:02X} {udsoncan.Response.Code.get_name(payload[2])}"}
    service = (BaseService.from_response_id(payload[0]) if response
               else BaseService.from_request_id(payload[0]))
    fields = {"uds": f"{service.get_name() if service else f'0x{payload[0]:02X}'} {'response' if response else 'request'}"}
    if service is not None and service.use_subfunction() and len(payload) > 1:
        fields["sub"] = f"0x{payload[1] & 0x7F:02X}" + (" suppressPosRsp" if payload[1] & 0x80 and not response else "")
    fields["bytes"] = payload.hex()
    return fields
