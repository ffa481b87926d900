"""ISO 15765-2 (ISO-TP) for the HCU's UDS channel, with can-isotp's transport state machines.

The HCU process owns one `can.Bus` and reads it once per control cycle; so the transport here
does no I/O of its own: the HCU hands it the frames of the diagnostic IDs (`on_frame`) and it
sends through the HCU's `send` function. `process()` runs can-isotp's `TransportLayerLogic`
(no threads) for the physical channel (request ID -> response ID, single and multi-frame) and the
functional one (0x7DF: single frames only, answered on the physical response ID).

Parameters (ISO 15765-2 on classic CAN): frames padded to 8 bytes with 0xCC, the HCU's flow
control asks for no gap between consecutive frames (STmin 0) and no blocks (BS 0), N_Bs and
N_Cr 1000 ms. Malformed frames (a consecutive frame out of sequence, a flow control in the wrong
state, a truncated first frame, ...) are dropped by can-isotp; `errors` counts them by name.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from typing import Callable

import can
import isotp

from isg_hil.bus.codec import DiagnosticIds

PARAMS = {"stmin": 0, "blocksize": 0, "tx_padding": 0xCC, "tx_data_min_length": 8, "tx_data_length": 8,
          "rx_flowcontrol_timeout": 1000, "rx_consecutive_frame_timeout": 1000, "max_frame_size": 4095,
          "blocking_send": False, "can_fd": False, "logger_name": "isg-hil.isotp"}
# can-isotp logs each dropped frame; the HCU counts them (`errors`) and must not print in its cycle
logging.getLogger(PARAMS["logger_name"]).addHandler(logging.NullHandler())
logging.getLogger(PARAMS["logger_name"]).propagate = False


class ServerTransport:
    def __init__(self, ids: DiagnosticIds, send: Callable[[can.Message], None]):
        self.ids = ids
        self.send_frame = send
        self.errors: Counter = Counter()
        self._rx_physical: deque = deque()
        self._rx_functional: deque = deque()
        self.physical = isotp.TransportLayerLogic(
            rxfn=lambda timeout: self._rx_physical.popleft() if self._rx_physical else None, txfn=self._tx,
            address=isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=ids.request, txid=ids.response),
            error_handler=self._error, params=PARAMS)
        self.functional = None
        if ids.functional is not None:
            self.functional = isotp.TransportLayerLogic(
                rxfn=lambda timeout: self._rx_functional.popleft() if self._rx_functional else None, txfn=self._tx,
                address=isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=ids.functional, txid=ids.response),
                error_handler=self._error, params=PARAMS)
        self.ids_handled = {ids.request} | ({ids.functional} if ids.functional is not None else set())
        self._busy = False                   # a state machine may have work: a frame in, a timer, a send

    def on_frame(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
            self.errors["not a classic 11-bit data frame"] += 1
            return
        frame = isotp.CanMessage(arbitration_id=msg.arbitration_id, dlc=msg.dlc, data=bytes(msg.data), extended_id=False)
        (self._rx_physical if msg.arbitration_id == self.ids.request else self._rx_functional).append(frame)
        self._busy = True

    def process(self) -> list[tuple[bytes, bool]]:
        """Run the state machines on the frames handed in; the complete requests: (payload, functional).

        Once both state machines are idle (no frame handed in left unread, nothing being received,
        so no timer running, and nothing to send), they are not run again until a frame is handed
        in or a response is queued: most HCU cycles see no UDS frame."""
        out = []
        if not self._busy:
            return out
        self.physical.process()
        while (payload := self.physical.recv()) is not None:
            out.append((bytes(payload), False))
        if self.functional is not None:
            self.functional.process()
            while (payload := self.functional.recv()) is not None:
                out.append((bytes(payload), True))
        self._busy = bool(self._rx_physical or self._rx_functional) or any(
            t.is_rx_active() or t.transmitting() for t in (self.physical, self.functional) if t is not None)
        return out

    def send(self, payload: bytes) -> None:
        """Queue a response; its first frame (or single frame) goes out now."""
        self.physical.send(payload)
        self.physical.process(do_rx=False)
        self._busy = True

    def _tx(self, frame: isotp.CanMessage) -> None:
        self.send_frame(can.Message(arbitration_id=frame.arbitration_id, data=bytes(frame.data), is_extended_id=False,
                                    is_rx=False))

    def _error(self, error: Exception) -> None:
        self.errors[type(error).__name__] += 1
