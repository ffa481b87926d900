"""A diagnostic tester: udsoncan's client over can-isotp on any python-can bus.

`UdsTester(bus, ids)` is what `isg-hil diag` and the harness's `uds` fixture use: the udsoncan
`Client` (`tester.client`) with the HCU's DID codecs configured, and a few calls that return
plain values (`dtcs`, `read`, `clear`). A negative response raises udsoncan's
`NegativeResponseException` (its `.response.code` is the NRC); no answer within the timeouts
raises `TimeoutException`.
"""

from __future__ import annotations

import logging
import time

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection

from isg_hil.bus.codec import DiagnosticIds
from isg_hil.diag import dids
from isg_hil.diag.dtc import AVAILABILITY_MASK
from isg_hil.diag.transport import PARAMS

#: P2 and P2* client timeouts with margin over the server's (50 ms, 5 s): a tester on a shared
#: machine must not call a late scheduler slot a missing ECU
P2_TIMEOUT_S = 0.5
P2_STAR_TIMEOUT_S = 6.0
LOGGERS = ("UdsClient", "Connection[isg-hil tester]")
for _name in LOGGERS:             # udsoncan logs every timeout; a tester's caller reports them itself
    logging.getLogger(_name).addHandler(logging.NullHandler())
    logging.getLogger(_name).propagate = False


class _Stack(isotp.CanStack):
    """can-isotp's stack on python-can, whose receive thread outlives a closed bus quietly (the
    requests then time out) instead of dying with a traceback."""

    def _rx_canbus(self, timeout):
        try:
            return super()._rx_canbus(timeout)
        except can.CanError:
            time.sleep(timeout or 0.01)
            return None


class _Connection(PythonIsoTpConnection):
    """udsoncan's ISO-TP connection that keeps when its last wait for an answer ended (epoch s):
    what a tester has seen of the server lies before it."""

    answered_wall: float | None = None

    def wait_frame(self, timeout=None, exception=False):
        try:
            return super().wait_frame(timeout=timeout, exception=exception)
        finally:
            self.answered_wall = time.time()


class UdsTester:
    def __init__(self, bus, ids: DiagnosticIds, request_timeout_s: float = 8.0):
        """`bus` is the tester's own: it is filtered to the HCU's response ID (a tester on the
        embedded bus otherwise handles every frame of the bus in its ISO-TP threads, and a read then
        takes several HCU cycles at a high time scale)."""
        self.ids = ids
        bus.set_filters([{"can_id": ids.response, "can_mask": 0x7FF, "extended": False}])
        self.stack = _Stack(bus, address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.request,
                                                               rxid=ids.response), params=PARAMS)
        self.functional_stack = None
        if ids.functional is not None:
            self.functional_stack = isotp.TransportLayerLogic(
                rxfn=lambda timeout: None, txfn=lambda msg: bus.send(_to_can(msg)),
                address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=ids.functional, rxid=ids.response),
                params=PARAMS)
        self.connection = _Connection(self.stack, name="isg-hil tester")
        config = dict(udsoncan.configs.default_client_config)
        config.update(data_identifiers=dict(dids.CODECS), request_timeout=request_timeout_s,
                      p2_timeout=P2_TIMEOUT_S, p2_star_timeout=P2_STAR_TIMEOUT_S,
                      exception_on_unexpected_response=True, use_server_timing=False)
        self.client = Client(self.connection, config=config)

    def __enter__(self) -> "UdsTester":
        self.client.open()
        return self

    def __exit__(self, *exc) -> None:
        self.client.close()

    @property
    def answered_wall(self) -> float | None:
        """When the tester's last wait for an answer ended (answered or timed out; epoch s), None
        before its first request: a failure judged on its answers was seen by then."""
        return self.connection.answered_wall

    # --- plain values --------------------------------------------------------------------------
    def dtcs(self, mask: int = AVAILABILITY_MASK) -> list[tuple[int, int]]:
        """(DTC number, status byte) of every DTC whose status matches `mask` (0x19 0x02)."""
        response = self.client.get_dtc_by_status_mask(mask)
        return [(d.id, d.status.get_byte_as_int()) for d in response.service_data.dtcs]

    def supported_dtcs(self) -> list[tuple[int, int]]:
        response = self.client.get_supported_dtc()
        return [(d.id, d.status.get_byte_as_int()) for d in response.service_data.dtcs]

    def dtc_count(self, mask: int) -> int:
        return self.client.get_number_of_dtc_by_status_mask(mask).service_data.dtc_count

    def read(self, *identifiers: int) -> dict:
        return dict(self.client.read_data_by_identifier(list(identifiers)).service_data.values)

    def clear(self, group: int = 0xFFFFFF) -> None:
        self.client.clear_dtc(group)

    def raw(self, payload: bytes, functional: bool = False) -> bytes | None:
        """Send a payload as it is (for malformed requests); the response payload, None without one."""
        if functional:
            self.functional_stack.send(payload, target_address_type=isotp.TargetAddressType.Functional)
            self.functional_stack.process()
        else:
            self.connection.send(payload)
        try:
            return bytes(self.connection.wait_frame(timeout=P2_TIMEOUT_S, exception=True))
        except udsoncan.exceptions.TimeoutException:
            return None


def _to_can(msg: isotp.CanMessage):
    import can

    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_extended_id=False)
