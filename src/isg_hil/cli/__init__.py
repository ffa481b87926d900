"""`isg-hil`: one module per verb, each with `add_subparser(subparsers)` that registers its parser
and handler (`func`); this module only wires them.

Offline: `simulate`, `plot`, `sweep`, `study`, `optimal`, `fmu`, `compile`, `benchmark`. On a bus:
`plant`, `run`, `hcu`, `diag`, `trace`, `replay`. The options several verbs share are defined once
in `options.py`; the plant side of a bus run (`plant`, `run`) is in `bench.py`.

User mistakes (bad options, bad calibration, a missing run directory) end with one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from isg_hil import config
from isg_hil.bus.codec import ContractError
from isg_hil.bus.embedded import EmbeddedBusError
from isg_hil.bus.selection import BusSelectionError
from isg_hil.bus.trace import TraceError
from isg_hil.cli import (benchmark, compile, diag, fmu, hcu, optimal, plant, plot, replay, run, simulate, study,
                             sweep, trace)
from isg_hil.cli.common import UserError
from isg_hil.cycles import CycleError
from isg_hil.fmu.export import FmuError
from isg_hil.options import SimulationError
from isg_hil.plot import PlotError
from isg_hil.shell.common import ShellError
from isg_hil.shell.faults import FaultError
from isg_hil.studies.lookahead import StudyError
from isg_hil.studies.optimal import OptimalError
from isg_hil.sweeps import SweepError

VERBS = (simulate, plot, sweep, study, optimal, fmu, compile, benchmark, plant, run, hcu, diag, trace, replay)
USER_ERRORS = (UserError, config.ConfigError, CycleError, SimulationError, PlotError, ContractError,
               BusSelectionError, ShellError, TraceError, EmbeddedBusError, SweepError, StudyError, OptimalError,
               FaultError, FmuError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="isg-hil", description="ISG hybrid powertrain: offline model, CAN-bus "
                                                                 "bench and HCU acceptance tools")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for verb in VERBS:
        verb.add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except USER_ERRORS as exc:
        print(f"isg-hil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("isg-hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:            # `isg-hil trace decode T.log | head`
        sys.stderr.close()
        return 0
