"""`isg-hil compile`: the model core into numba's disk cache now, not at the start of a run."""

from __future__ import annotations

import sys
import time

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("compile", help="compile the model core into numba's disk cache now, not at the start "
                                              "of a run")
    options.add_ecus(p)
    p.set_defaults(func=compile_core)


def compile_core(args) -> int:
    """Every entry point of the core compiled (or loaded) once, so that a plant or HCU process started
    afterwards loads machine code from the cache instead of compiling for tens of seconds first."""
    from isg_hil import config, jit, sim
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.packing import FramePacker
    from isg_hil.bus.supervision import Supervision
    from isg_hil.diag.monitors import Monitors
    from isg_hil.options import RunOptions
    from isg_hil.cycles import load_cycle
    from isg_hil.shell.hcu import HcuNode
    from isg_hil.shell.plant import PlantProcess, RealtimeOptions

    if not jit.ENABLED:
        print("isg-hil: the model runs as plain Python here: nothing to compile", file=sys.stderr)
        return 0
    started = time.perf_counter()
    cal = config.load_calibration(args.ecus)
    sim.compile_core(cal)
    # and what the plant and the HCU compile beside it: frame packing, receive supervision, the HCU's
    # cycle on frames, DTC monitors
    contract = BusContract(None)
    HcuNode(None, contract, sim.Hcu(cal, RunOptions()), RunOptions().cycle_s)
    PlantProcess(None, {}, contract, cal, load_cycle("nedc", RunOptions().cycle_s, t_to=1.0), RunOptions(),
                 RealtimeOptions())
    FramePacker(contract.commands)
    Supervision(contract.status)
    Monitors(contract, config.load_table(args.ecus, "hcu", "diagnostics", config.HcuDiagnostics))
    seconds = time.perf_counter() - started
    print(f"isg-hil: model core ready in {seconds:.1f} s (numba cache {jit.cache_dir(jit.source_digest())})",
          file=sys.stderr)
    return 0
