"""`isg-hil trace decode|stats|plot|convert|diff`: traces (candump -L, ASC, BLF, MF4) read with the DBC."""

from __future__ import annotations

import json
from pathlib import Path

from isg_hil.cli import options
from isg_hil.cli.common import print_diffs, recorded_time_scale, say, warn


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("trace", help="decode, inspect, plot, convert and compare traces")
    verbs = p.add_subparsers(dest="trace_command", required=True)
    q = verbs.add_parser("decode", help="the decoded signals of every frame (a listing, or CSV with --csv)")
    q.add_argument("file", type=Path)
    q.add_argument("--csv", type=Path, default=None, metavar="FILE", help="write time_s,message,signal,value rows")
    q.add_argument("--dbc", type=Path, default=None)
    q.set_defaults(func=decode)
    q = verbs.add_parser("stats", help="per-message counts and periods against GenMsgCycleTime")
    q.add_argument("file", type=Path)
    q.add_argument("--dbc", type=Path, default=None)
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")
    q.set_defaults(func=stats)
    q = verbs.add_parser("plot", help="plot decoded signals over time")
    q.add_argument("file", type=Path)
    q.add_argument("signals", nargs="+", metavar="SIGNAL", help="DBC signal names")
    q.add_argument("--out", type=Path, default=None, help="figure file, .png or .svg (default: TRACE.png)")
    q.add_argument("--time-scale", type=options.positive_float, default=None, metavar="K",
                   help="time scale the trace was recorded at (default: its summary.json, else 1)")
    q.add_argument("--dbc", type=Path, default=None)
    q.set_defaults(func=plot)
    q = verbs.add_parser("convert", help="convert between candump .log, .asc, .blf (and python-can's other formats)")
    q.add_argument("source", type=Path)
    q.add_argument("target", type=Path)
    q.set_defaults(func=convert)
    q = verbs.add_parser("diff", help="compare two traces by decoded signals, with tolerances")
    q.add_argument("first", type=Path)
    q.add_argument("second", type=Path)
    q.add_argument("--dbc", type=Path, default=None)
    q.add_argument("--tol", type=options.tolerance, action="append", default=[], metavar="SIGNAL=TOL",
                   help="tolerance of one signal in DBC units (default: exact for integers, two resolution steps)")
    q.add_argument("--allow", type=options.share, default=0.0, metavar="SHARE", help="accepted share of mismatched frames")
    q.add_argument("--slack", type=options.positive_float, default=1.5, metavar="CYCLES",
                   help="time slack (default 1.5 cycles)")
    q.add_argument("--skip", type=options.seconds, default=0.0, metavar="S", help="do not compare the first S seconds")
    q.add_argument("--time-scale", type=options.positive_float, default=None, metavar="K",
                   help="time scale of the recordings (default: the first trace's summary.json, else 1)")
    q.add_argument("--json", action="store_true", help="print the comparison as JSON")
    q.set_defaults(func=diff)


def _contract(args):
    from isg_hil.bus.codec import BusContract

    return BusContract(args.dbc)


def convert(args) -> int:
    from isg_hil.bus.trace import convert_trace

    n = convert_trace(args.source, args.target, warn)
    say(f"{n} frames: {args.source} -> {args.target}")
    return 0


def decode(args) -> int:
    from isg_hil.bus.trace import decode_frames, decode_to_csv

    contract = _contract(args)
    if args.csv is not None:
        rows = decode_to_csv(args.file, contract, args.csv, warn)
        say(f"{rows} signal values -> {args.csv}")
        return 0
    for t, name, signals in decode_frames(args.file, contract, warn):
        text = " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in signals.items())
        print(f"{t:.6f} {name or 'unknown'} {text}")
    return 0


def diff(args) -> int:
    from isg_hil.bus.compare import compare
    from isg_hil.shell.common import ShellError
    from isg_hil.shell.replay import frames_of

    contract = _contract(args)
    a, b = frames_of(args.first, contract, warn), frames_of(args.second, contract, warn)
    scale = args.time_scale or recorded_time_scale(args.first)
    diffs = compare(contract, a, b, scale, args.skip, args.slack, dict(args.tol), args.allow,
                    messages=contract.commands + contract.status)
    if not any(d.compared for d in diffs):
        raise ShellError(f"{args.first} and {args.second} have no DBC message in common to compare")
    return 1 if print_diffs(f"{args.first} vs {args.second}", diffs, args.json) else 0


def plot(args) -> int:
    from isg_hil.plot import plot_trace_signals

    contract = _contract(args)
    scale = args.time_scale or recorded_time_scale(args.file)
    print(plot_trace_signals(args.file, contract, args.signals, args.out, scale, warn))
    return 0


def stats(args) -> int:
    from isg_hil.bus.trace import trace_stats

    table_of = trace_stats(args.file, _contract(args), warn)
    if args.json:
        print(json.dumps(table_of, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=str(args.file))
    for col in ("message", "frames", "period median ms", "period p99 ms", "DBC cycle ms", "CRC errors"):
        table.add_column(col, justify="left" if col == "message" else "right")
    ms = lambda x: "-" if x is None else f"{x * 1000:.3f}"
    for name, s in sorted(table_of.items()):
        table.add_row(name, str(s["frames"]), ms(s["period_s_median"]), ms(s["period_s_p99"]),
                      ms(s["cycle_time_s"]), str(s["crc_errors"]))
    Console().print(table)
    return 0
