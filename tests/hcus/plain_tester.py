"""A UDS tester written without isg-hil, as a diagnostics team would: python-can, can-isotp, udsoncan.

    python plain_tester.py [--request 0x7E2] [--response 0x7EA] [--mask 0x08]

It imports nothing from isg-hil. It opens the bus python-can's configuration names (`can.Bus()`:
`CAN_INTERFACE`, `CAN_CHANNEL`, `CAN_CONFIG`, e.g. the embedded bus's socketcand endpoint), reads
the VIN (0x22 F190) and the DTCs whose status matches the mask (0x19 0x02), and prints one line
per DTC: `U0111-87 0x2F`. Exit status 0 on a positive answer, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--request", type=lambda s: int(s, 0), default=0x7E2)
    p.add_argument("--response", type=lambda s: int(s, 0), default=0x7EA)
    p.add_argument("--mask", type=lambda s: int(s, 0), default=0x08)
    args = p.parse_args()
    bus = can.Bus()
    stack = isotp.CanStack(bus, address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=args.request,
                                                      rxid=args.response),
                           params={"tx_padding": 0xCC, "blocking_send": False})
    config = dict(udsoncan.configs.default_client_config)
    config["data_identifiers"] = {0xF190: udsoncan.AsciiCodec(17)}
    config["p2_timeout"] = 1.0
    try:
        with Client(PythonIsoTpConnection(stack), config=config) as client:
            vin = client.read_data_by_identifier(0xF190).service_data.values[0xF190]
            print(f"VIN {vin}")
            for dtc in client.get_dtc_by_status_mask(args.mask).service_data.dtcs:
                print(f"{dtc.id_iso()} 0x{dtc.status.get_byte_as_int():02X}")
    except udsoncan.exceptions.TimeoutException:
        print("no answer", file=sys.stderr)
        return 1
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
