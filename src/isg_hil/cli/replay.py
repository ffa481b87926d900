"""`isg-hil replay`: a trace's plant-side frames fed to an HCU, its commands compared with the recorded ones."""

from __future__ import annotations

import time
from contextlib import ExitStack
from pathlib import Path

from isg_hil.cli import options
from isg_hil.cli.common import print_diffs, recorded_time_scale, say, warn


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("replay", help="feed a trace's plant-side frames to an HCU and compare its commands")
    p.add_argument("trace", type=Path, help="a recorded trace (candump -L, ASC, BLF, ...)")
    options.add_bus(p)
    p.set_defaults(time_scale=None)      # default: the time scale in the trace's summary.json, else 1
    p.add_argument("--hcu-cmd", default=None, metavar="COMMAND", help="the HCU to replay to (default ours)")
    options.add_our_hcu(p)
    p.add_argument("--tol", type=options.tolerance, action="append", default=[], metavar="SIGNAL=TOL",
                   help="tolerance of one command signal in DBC units (default: two resolution steps)")
    p.add_argument("--slack", type=options.positive_float, default=1.5, metavar="CYCLES",
                   help="time slack of a match in message cycles (default 1.5)")
    p.add_argument("--allow", type=options.share, default=0.0, metavar="SHARE",
                   help="accept a signal with at most this share of mismatched frames (default 0)")
    p.add_argument("--skip", type=options.seconds, default=1.0, metavar="S",
                   help="do not compare the first S seconds (default 1)")
    p.add_argument("--out", type=Path, default=None, help="where replay-hcu.log goes (default: next to the trace)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(func=replay)


def replay(args) -> int:
    """Feed a trace's plant-side frames to an HCU; compare its commands with the recorded ones."""
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.selection import open_bus
    from isg_hil.shell import replay as replaying
    from isg_hil.shell.common import ShellError, StopFlag
    from isg_hil.shell.run import HcuProcess, bring_up_bus, hcu_command, our_hcu_command

    contract = BusContract(args.dbc)
    status, recorded = replaying.load_frames(args.trace, contract, warn)
    known = {b.signal for c in contract.commands for b in c.bindings}
    unknown = sorted(set(dict(args.tol)) - known)
    if unknown:
        raise ShellError(f"--tol: {unknown[0]} is not a command signal of {contract.path}")
    out = args.out or args.trace.parent
    scale = args.time_scale or recorded_time_scale(args.trace)
    longest_cycle = max(c.cycle_s for c in contract.status)
    status, recorded = replaying.from_hcu_start(status, recorded, (longest_cycle + 0.01) / scale)
    stop = StopFlag().install()
    with ExitStack() as stack:
        handle = bring_up_bus(stack, args.interface, args.channel, 0)
        bus = open_bus(handle.config)
        stack.callback(bus.shutdown)
        command = hcu_command(args.hcu_cmd, our_hcu_command(args.variant, args.regen, scale, args.dbc, None))
        hcu = HcuProcess(command, {**handle.environment, "ISG_HIL_TIME_SCALE": repr(scale)},
                         Path(out) / "replay-hcu.log")
        stack.callback(hcu.stop)
        if args.hcu_cmd is None:              # ours says when it is on the bus (it loads its compiled model first)
            hcu.wait_ready(30.0)
        time.sleep(0.5)                       # let the HCU join (and start its clock) before the first frame
        say(f"replaying {len(status)} status frames of {args.trace} ({status[-1][0]:.1f} s wall, "
            f"recorded at time scale {scale:g}) to HCU pid {hcu.pid}")
        replayed = replaying.replay(bus, status, stop, hcu.died, replaying.late_limit_s(contract, scale))
    slack_s = args.slack * max(c.cycle_s for c in contract.commands)

    def compare_with(excluded):
        return replaying.compare(contract, recorded, replayed.frames, scale, args.skip, args.slack, dict(args.tol),
                                 args.allow, excluded=excluded)

    diffs, code, note = replaying.judge(compare_with, replayed, scale, slack_s)
    if not any(d.compared for d in diffs):
        raise ShellError("the HCU sent no command frames during the replay (see replay-hcu.log)")
    print_diffs(f"replay of {args.trace}", diffs, args.json)
    if stop:
        return 130
    if note:
        say(note)
    return code
