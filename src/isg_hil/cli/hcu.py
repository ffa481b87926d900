"""`isg-hil hcu`: our HCU strategy as its own process on a bus, with its UDS server and fault memory."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("hcu", help="our HCU strategy as its own process on a bus")
    options.add_bus(p)
    p.set_defaults(time_scale=None)          # then ISG_HIL_TIME_SCALE, as `run --hcu-cmd` and the harness set it
    options.add_our_hcu(p)
    options.add_strategy(p)
    options.add_ecus(p)
    p.add_argument("--fault-memory", default=None, metavar="PATH|none",
                   help="the DTC memory file, kept across starts (default $ISG_HIL_HCU_MEMORY, else "
                        "~/.local/state/isg-hil/hcu-fault-memory.json; none: RAM only)")
    p.set_defaults(func=hcu)


def hcu_time_scale(given: float | None) -> float:
    """--time-scale, else ISG_HIL_TIME_SCALE (what `run --hcu-cmd` and the harness set), else 1."""
    if given is not None:
        return given
    text = os.environ.get("ISG_HIL_TIME_SCALE")
    if text is None:
        return 1.0
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        from isg_hil.shell.common import ShellError

        raise ShellError(f"ISG_HIL_TIME_SCALE={text!r}: must be a number > 0")
    return value


def fault_memory_path(given: str | None) -> Path | None:
    """--fault-memory PATH, 'none' (RAM only), else `$ISG_HIL_HCU_MEMORY` or the user's state directory."""
    from isg_hil.diag.memory_file import default_memory_path

    if given is None:
        return default_memory_path()
    return None if given.lower() == "none" else Path(given)


def hcu(args) -> int:
    """Our HCU strategy as its own process."""
    import can

    from isg_hil import config, jit, sim
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.selection import describe
    from isg_hil.options import RunOptions
    from isg_hil.run_inputs import with_strategy
    from isg_hil.shell.common import StopFlag
    from isg_hil.shell.hcu import BusLost, HcuNode
    from isg_hil.shell.run import join_bus

    stop = StopFlag().install()          # first: a SIGTERM during start-up still ends cleanly
    cal = with_strategy(config.load_calibration(args.ecus), args.strategy)
    contract = BusContract(args.dbc)
    opts = RunOptions(regen=args.regen, variant=args.variant)
    strategy = sim.Hcu(cal, opts)
    time_scale = hcu_time_scale(args.time_scale)
    from isg_hil.diag.ecu import DiagnosticServer       # here: udsoncan and can-isotp load for the HCU only

    diag_settings = config.load_table(args.ecus, "hcu", "diagnostics", config.HcuDiagnostics)
    memory_path = fault_memory_path(args.fault_memory)
    bus, bus_config = join_bus(args.interface, args.channel)
    node = HcuNode(bus, contract, strategy, opts.cycle_s, time_scale, stop=stop)
    if contract.diagnostics is not None:
        node.diag = DiagnosticServer(contract, diag_settings, memory_path, node.send_diagnostic, cal.hcu.strategy)
        for warning in node.diag.warnings:
            print(f"hcu: {warning}", file=sys.stderr)
    ids = contract.diagnostics
    uds = (f"UDS 0x{ids.request:03X}/0x{ids.response:03X}, fault memory {memory_path or 'in RAM only'}"
           if ids is not None else "no UDS (the DBC has no diagnostic messages)")
    print(f"hcu: on {describe(bus_config)}, variant {args.variant}, regen {strategy.regen_mode}, "
          f"torque split {cal.hcu.strategy}, {uds}, "
          f"time scale {time_scale:g}, {jit.LOOP} model", file=sys.stderr, flush=True)
    code = 0
    try:
        node.run()
    except BusLost as exc:
        print(f"hcu: {exc}", file=sys.stderr)
        code = 3
    finally:
        if node.diag is not None:
            node.diag.close()                  # the fault memory on disk before the process ends
        try:
            bus.shutdown()
        except Exception:  # the connection is already gone: finish python-can's own bookkeeping only
            can.BusABC.shutdown(bus)
        print(node.report(), file=sys.stderr, flush=True)
    return code
