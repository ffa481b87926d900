"""`isg-hil simulate`: a drive cycle offline, closed loop, as fast as the compiled model runs."""

from __future__ import annotations

import argparse
import sys
from functools import partial
from pathlib import Path

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="run a drive cycle offline, closed loop, as fast as possible")
    options.add_run(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<timestamp>)")
    p.add_argument("--quiet", action="store_true", help="print only the run directory")
    p.add_argument("--python", action="store_true",
                   help="run the model as plain Python (the same code, numba's NUMBA_DISABLE_JIT=1; about 100x slower)")
    p.add_argument("--hcu-knowledge", default="ours", metavar="ours|learn[:FILE]",
                   help="what the driver knows of the HCU's pedal map and regeneration (eq. 44-48): ours (default) or "
                        "learn (learned while driving, from the linear pedal or FILE's tables; writes "
                        "OUT/learned_hcu.toml)")
    p.set_defaults(func=simulate)


def _progress(quiet: bool):
    """A rich progress bar on a terminal; nothing otherwise."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("[bold]simulating"), BarColumn(), TextColumn("{task.percentage:>5.1f} %"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("run", total=1.0)
    return bar, (lambda fraction: bar.update(task, completed=fraction))


def simulate(args: argparse.Namespace) -> int:
    from isg_hil import jit, sim
    from isg_hil.fmu.plant_fmu import open_plant_fmu
    from isg_hil.run_inputs import hcu_knowledge, prepare_run, seed_learning, write_learned_hcu
    from isg_hil.rundir import print_summary, summary_of, write_run

    if args.python and jit.ENABLED:
        return _rerun_as_python()
    cal, opts, cycle, out = prepare_run(args)
    cal = hcu_knowledge(cal, args.hcu_knowledge, offline=True)
    plant = open_plant_fmu(args.plant_fmu, args.fmu_map, opts.dt)
    extra = {"plant": {"fmu": str(args.plant_fmu), "map": str(args.fmu_map),
                       "outputs_not_given": plant.missing_outputs}} if plant is not None else {}
    bar, progress = _progress(args.quiet)
    seed = partial(seed_learning, cal, spec=args.hcu_knowledge)
    try:
        if bar is not None:
            with bar:
                result = sim.run(cycle, cal, opts, progress, plant=plant, prepare_state=seed)
        else:
            result = sim.run(cycle, cal, opts, plant=plant, prepare_state=seed)
    except sim.PlantStepError as exc:          # what ran is written, then the one line
        write_run(out, summary_of(exc.result, cal, args.cycle, args.repeat, (args.t_from, args.t_to),
                                  completed=False, **extra), exc.result.timeseries)
        raise sim.SimulationError(f"{exc} (the run up to there is in {out})") from None
    finally:
        if plant is not None:
            plant.close()
    if cal.driver.learn.enabled:
        write_learned_hcu(out, cal, result.state, f"offline, {args.cycle}")
        extra["hcu_knowledge"] = "learn"
    summary = summary_of(result, cal, args.cycle, args.repeat, (args.t_from, args.t_to), **extra)
    write_run(out, summary, result.timeseries)
    if args.quiet:
        print(out)
    else:
        print_summary(out, summary)
    return 0


def _rerun_as_python() -> int:
    """This command again in a process whose model runs as plain Python (numba's own switch)."""
    import os
    import subprocess

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    return subprocess.call([sys.executable, "-m", "isg_hil.cli", *sys.argv[1:]], env=env)
