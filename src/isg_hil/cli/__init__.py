"""`isg-hil`: one module per verb, each with `add_subparser(subparsers)` that registers its parser
and handler (`func`); this module only wires them.

Offline: `simulate`, `plot`, `sweep`, `study`, `optimal`, `fmu`, `compile`, `benchmark`. On a bus:
`plant`, `run`, `hcu`, `diag`, `trace`, `replay`. The options several verbs share are defined once
in `options.py`; the plant side of a bus run (`plant`, `run`) is in `bench.py`.

User mistakes (bad options, bad calibration, a missing run directory) end with one line on
stderr and exit status 2, never a traceback (`isg_hil.errors.UserError`, the base of each module's
error class). A verb imports what it needs when it runs, so that a process (the HCU, a plant) pays
only for its own imports.
"""

from __future__ import annotations

import argparse
import sys

from isg_hil.cli import (benchmark, compile, diag, fmu, hcu, optimal, plant, plot, replay, run, simulate, study,
                             sweep, trace)
from isg_hil.bus import mf4
from isg_hil.errors import UserError

VERBS = (simulate, plot, sweep, study, optimal, fmu, compile, benchmark, plant, run, hcu, diag, trace, replay)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="isg-hil", description="ISG hybrid powertrain: offline model, CAN-bus "
                                                                 "bench and HCU acceptance tools")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for verb in VERBS:
        verb.add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    mf4.defer()                             # first: python-can loads asammdf only when an MF4 is read or written
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:                # every module's own error class derives from it
        print(f"isg-hil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("isg-hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:            # `isg-hil trace decode T.log | head`
        sys.stderr.close()
        return 0
