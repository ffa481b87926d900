"""`isg-hil diag`: a diagnostic tester against a running bench or any python-can bus.

    isg-hil diag dtc [--mask 0x09]     DTCs with their status bits in words (0x19 0x02)
    isg-hil diag supported             every DTC the HCU knows (0x19 0x0A)
    isg-hil diag clear [DTC]           ClearDiagnosticInformation (all, or one DTC like U0111-87)
    isg-hil diag did F190 0100 ...     ReadDataByIdentifier, decoded
    isg-hil diag reset [hard|soft]     extended session, then ECUReset

The bus is chosen as for the other commands (`--interface/--channel`, python-can's config,
vcan0, else the embedded bus of a running `isg-hil run` or `plant` on its well-known port).
"""

from __future__ import annotations

import argparse
import time

from isg_hil.diag import dids
from isg_hil.diag.dtc import CONFIRMED, PENDING, TEST_FAILED, dtc_table, format_dtc, parse_dtc, status_words


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("diag", help="a UDS tester: read and clear the HCU's DTCs, read DIDs (ISO 14229 over ISO-TP)")
    p.add_argument("--interface", default=None, help="python-can interface (default: as `isg-hil hcu` joins)")
    p.add_argument("--channel", default=None, help="python-can channel")
    p.add_argument("--dbc", default=None, help="bus contract with the diagnostic IDs (default dbc/isg_hybrid.dbc)")
    p.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for the bus and the HCU to answer (a bench that is starting)")
    verbs = p.add_subparsers(dest="diag_command", required=True)
    q = verbs.add_parser("dtc", help="DTCs whose status matches a mask, with their status in words")
    q.add_argument("--mask", type=_byte, default=0x2F,
                   help="status mask (default 0x2F: failed now, this cycle or since the last clear, pending or "
                        "confirmed; 0xFF: every DTC with a bit set)")
    verbs.add_parser("supported", help="every DTC the HCU supports, with its status")
    q = verbs.add_parser("clear", help="clear the fault memory (all DTCs, or one)")
    q.add_argument("dtc", nargs="?", default=None, help="one DTC, e.g. U0111-87 (default: all)")
    q = verbs.add_parser("did", help="read data identifiers")
    q.add_argument("identifiers", nargs="+", metavar="DID", help="hex (F190) or a name: " + ", ".join(
        n.lower().replace(" ", "-") for n in dids.NAMES.values()))
    q = verbs.add_parser("reset", help="ECUReset (in the extended session; the vehicle must stand still)")
    q.add_argument("kind", nargs="?", choices=("hard", "soft"), default="hard")
    p.set_defaults(func=diag)


def _byte(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        value = -1
    if not 0 <= value <= 0xFF:
        raise argparse.ArgumentTypeError(f"{text!r} is not a status mask 0x00..0xFF")
    return value


def diag(args) -> int:
    import udsoncan

    from isg_hil.bus.codec import BusContract
    from isg_hil.diag.tester import UdsTester
    from isg_hil.shell.common import ShellError
    from isg_hil.shell.run import join_bus

    contract = BusContract(args.dbc)
    ids = contract.diagnostics
    if ids is None:
        raise ShellError(f"{contract.path} has no diagnostic messages (DiagRequest/DiagResponse)")
    group = None
    if args.diag_command == "clear" and args.dtc is not None:
        try:
            group = parse_dtc(args.dtc)
        except ValueError as exc:
            raise ShellError(str(exc)) from None
    identifiers = []
    if args.diag_command == "did":
        try:
            identifiers = [dids.parse_did(text) for text in args.identifiers]
        except ValueError as exc:
            raise ShellError(str(exc)) from None
    deadline = time.monotonic() + args.wait
    while True:
        try:
            bus, config = join_bus(args.interface, args.channel)
            break
        except ShellError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.5)
    where = f"0x{ids.request:03X}/0x{ids.response:03X} on {config.get('interface')}:{config.get('channel', '')}"
    texts = _texts(contract)
    try:
        with UdsTester(bus, ids) as tester:
            while True:                        # --wait: until the HCU answers a TesterPresent
                try:
                    tester.client.tester_present()
                    break
                except udsoncan.exceptions.TimeoutException:
                    if time.monotonic() >= deadline:
                        raise
            if args.diag_command in ("dtc", "supported"):
                records = tester.dtcs(args.mask) if args.diag_command == "dtc" else tester.supported_dtcs()
                if not records:
                    print(f"no DTC matches status mask 0x{args.mask:02X}")
                for number, status in records:
                    print(f"{format_dtc(number)}  {_state(status):<9} 0x{status:02X}  {texts.get(number, '')}")
                    print(f"           {' '.join(status_words(status)) or '(no bit set)'}")
            elif args.diag_command == "clear":
                tester.clear(0xFFFFFF if group is None else group)
                print(f"cleared {'all DTCs' if group is None else format_dtc(group)}")
            elif args.diag_command == "did":
                known = [d for d in identifiers if d in dids.CODECS]
                for did, value in (tester.read(*known).items() if known else ()):
                    print(f"{did:04X}  {dids.NAMES.get(did, ''):<20} {_did_text(did, value)}")
                for did in (d for d in identifiers if d not in dids.CODECS):   # not ours: raw bytes
                    answer = tester.raw(b"\x22" + did.to_bytes(2, "big"))
                    if answer is None:
                        raise udsoncan.exceptions.TimeoutException("no answer")
                    if answer[:1] == b"\x7f" and len(answer) == 3:
                        raise ShellError(f"DID {did:04X}: NRC 0x{answer[2]:02X} {udsoncan.Response.Code.get_name(answer[2])}")
                    print(f"{did:04X}  {'(raw)':<20} {answer[3:].hex(' ')}")
            else:
                tester.client.change_session(udsoncan.services.DiagnosticSessionControl.Session.extendedDiagnosticSession)
                kind = udsoncan.services.ECUReset.ResetType
                tester.client.ecu_reset(kind.hardReset if args.kind == "hard" else kind.softReset)
                print(f"{args.kind} reset done")
    except udsoncan.exceptions.NegativeResponseException as exc:
        code = exc.response.code
        raise ShellError(f"the HCU refused: NRC 0x{code:02X} {udsoncan.Response.Code.get_name(code)}") from None
    except udsoncan.exceptions.TimeoutException:
        raise ShellError(f"no UDS answer on {where} (is an HCU with diagnostics on this bus?)") from None
    except (udsoncan.exceptions.UnexpectedResponseException, udsoncan.exceptions.InvalidResponseException) as exc:
        raise ShellError(f"the HCU's answer is not valid UDS: {str(exc).splitlines()[0]}") from None
    finally:
        bus.shutdown()
    return 0


def _state(status: int) -> str:
    if status & CONFIRMED:
        return "confirmed"
    if status & PENDING:
        return "pending"
    if status & TEST_FAILED:
        return "failed"
    return "stored"


def _texts(contract) -> dict[int, str]:
    senders = list(dict.fromkeys(c.sender for c in contract.status))
    return {x.number: x.text for x in dtc_table(senders)}


def _did_text(did: int, value) -> str:
    if did == dids.SOC:
        return f"{value * 100:.2f} %"
    if did == dids.DEGRADED:
        names = [p for i, p in enumerate(dids.PEER_BITS) if value & (1 << i)]
        names += ["waiting for peers"] * bool(value & dids.WAITING_FOR_PEERS) + ["ISG inhibited"] * bool(value & dids.ISG_INHIBITED)
        return f"0x{value:04X} " + (", ".join(f"{n} timed out" if n in dids.PEER_BITS else n for n in names) or "none")
    if did == dids.STRATEGY:
        return dids.STRATEGIES[value] if value < len(dids.STRATEGIES) else f"{value}"
    return str(value)
