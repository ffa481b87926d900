"""`isg-hil` command line: `simulate` (offline closed loop), `plot`, and the bus commands
`plant`, `hcu`, `run`, `trace` (`isg_hil.shell.commands`).

User mistakes (bad options, bad calibration, a missing run directory) end with one line on
stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from pathlib import Path

from isg_hil import config, jit, sim
from isg_hil.benchmarks import GROUPS as BENCHMARK_GROUPS
from isg_hil.bus.codec import ContractError
from isg_hil.bus.embedded import EmbeddedBusError
from isg_hil.bus.selection import BusSelectionError
from isg_hil.bus.trace import TraceError
from isg_hil.cycles import CYCLES, CycleError
from isg_hil.options import DRIVERS, REGEN_MODES, VARIANTS, SimulationError
from isg_hil.plot import PlotError, plot_run
from isg_hil.run_inputs import add_strategy_option, hcu_knowledge, prepare_run, seed_learning, write_learned_hcu
from isg_hil.rundir import print_summary, summary_of, write_run
from isg_hil.shell import commands as bus_commands
from isg_hil.shell import diagnose
from isg_hil.shell.common import ShellError
from isg_hil.studies import lookahead as study_defaults
from isg_hil.studies.lookahead import StudyError
from isg_hil.studies.optimal import OptimalError
from isg_hil.sweeps import SweepError
from isg_hil.shell.faults import FaultError
from isg_hil.fmu.export import FmuError

USER_ERRORS = (config.ConfigError, CycleError, SimulationError, PlotError, ContractError, BusSelectionError,
               ShellError, TraceError, EmbeddedBusError, SweepError, StudyError,
               OptimalError, FaultError, FmuError)


class UserError(Exception):
    """A mistake in the command line."""


def _number(convert, accept, requirement: str, what: str):
    """An argparse type: `convert` the text, then check it with `accept` (one-line errors)."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"must be {requirement}, got {text}")
        return value

    return parse


_positive_float = _number(float, lambda x: x > 0, "> 0", "a number")
_seconds = _number(float, lambda x: x >= 0, ">= 0", "a number of seconds")
_repeat = _number(int, lambda x: x >= 1, "at least 1", "a whole number")


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cycle", default="nedc", choices=sorted(CYCLES), help="drive cycle (default nedc)")
    p.add_argument("--repeat", type=_repeat, default=1, help="run the cycle N times in series (default 1)")
    p.add_argument("--from", dest="t_from", type=_seconds, default=None, metavar="S", help="start of the segment (s)")
    p.add_argument("--to", dest="t_to", type=_seconds, default=None, metavar="S", help="end of the segment (s)")
    p.add_argument("--driver", default="lookahead", choices=DRIVERS, help="driver model (default lookahead)")
    p.add_argument("--regen", default="reg3", choices=REGEN_MODES, help="regenerative braking (default reg3)")
    p.add_argument("--variant", default="torquesplit", choices=list(VARIANTS), help="vehicle variant of Table 3")
    add_strategy_option(p)
    p.add_argument("--dt", type=_positive_float, default=0.001, metavar="SECONDS", help="plant step (default 0.001)")
    p.add_argument("--soc", type=float, default=None, help="initial SoC (default bms.toml soc_initial)")
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory (default: the repository's ecus/)")
    p.add_argument("--plant-fmu", type=Path, default=None, metavar="PATH.fmu",
                   help="an FMI 2.0 co-simulation FMU as the plant (docs/fmu.md); needs --fmu-map")
    p.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.toml",
                   help="the FMU's variables for the plant's inputs and outputs, units, signs, parameters")


def cmd_sweep(args) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from isg_hil.sweeps import load_sweep_file, sweep, write_table

    spec = load_sweep_file(args.file)
    executor = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        rows = sweep(spec["grid"], spec["cycle"], spec["repeat"], spec["t_from"], spec["t_to"], executor, args.ecus)
    finally:
        if executor is not None:
            executor.shutdown()
    out = args.out or Path(args.file).with_suffix(".csv")
    write_table(rows, out)
    print(out)
    return 0


def cmd_study(args) -> int:
    return {"lookahead": cmd_study_lookahead, "learning": cmd_study_learning}[args.study](args)


def cmd_study_learning(args) -> int:
    """The learning driver against our HCU, cycle after cycle (`studies/learning.py`)."""
    from isg_hil.studies import learning

    rows = learning.run_study(args.cycle, args.cycles, args.ecus)
    paths = learning.write_outputs(rows, args.cycle, args.out)
    print(learning.markdown(rows, args.cycle), end="")
    for path in paths:
        print(path)
    return 0


def cmd_study_lookahead(args) -> int:
    """The grid of the look-ahead study, its table, choices and figure (`studies/lookahead.py`)."""
    import os
    import time
    from concurrent.futures import ProcessPoolExecutor

    from isg_hil.cycles import CYCLES as KNOWN
    from isg_hil.studies import lookahead as la
    from isg_hil.studies.lookahead_figure import draw

    cycles = la.parse_list(args.cycle, "--cycle")
    unknown = [c for c in cycles if c not in KNOWN]
    if unknown:
        raise UserError(f"--cycle: unknown cycle '{unknown[0]}' (known: {', '.join(sorted(KNOWN))})")
    regens = la.parse_list(args.regen, "--regen")
    if any(r not in REGEN_MODES for r in regens):
        raise UserError(f"--regen {args.regen!r}: each must be one of {', '.join(REGEN_MODES)}")
    steps = la.parse_list(args.steps, "--steps", int)
    study = la.Study(tuple(cycles), tuple(la.parse_range(args.t_ad)), tuple(steps), tuple(regens))
    workers = args.workers or os.cpu_count() or 1
    print(f"{study.points} points ({len(study.cycles)} cycles x {len(study.t_ad)} t_ad x {len(study.steps)} N x "
          f"{len(study.regens)} regeneration modes) on {workers} processes", flush=True)
    started = time.perf_counter()
    executor = ProcessPoolExecutor(workers) if workers > 1 else None
    try:
        rows = la.run_study(study, executor, args.ecus)
    finally:
        if executor is not None:
            executor.shutdown()
    wall = time.perf_counter() - started
    best = la.best_choices(rows)
    references = {(c, r): la.target_switches(c, r, args.ecus) for c in study.cycles for r in study.regens}
    paths = la.write_outputs(rows, best, references, args.out) + draw(rows, best, args.out)
    print(Path(args.out / "best.md").read_text(), end="")
    print(f"grid run in {wall:.1f} s ({study.points / wall:.1f} points/s)")
    for path in paths:
        print(path)
    return 0


def cmd_optimal(args) -> int:
    """The DP fuel bound of a cycle, its trajectories and the rule-based HCU's beside it."""
    from isg_hil.studies.optimal import fuel_bound, replay, write_bound

    if args.variant != "torquesplit":
        raise UserError(f"--variant {args.variant}: the bound is for the torque-split hybrid (torquesplit)")
    bound = fuel_bound(args.cycle, args.step, args.soc_step, args.controls, args.soc, args.terminal_soc,
                       args.t_from, args.t_to, args.ecus)
    rule_dir = args.out / "rule_based"
    cal, opts, cycle, _ = prepare_run(argparse.Namespace(**{**vars(args), "out": rule_dir, "driver": "lookahead",
                                                            "regen": "reg3", "repeat": 1, "dt": 0.001}))
    result = sim.run(cycle, cal, opts)
    rule = summary_of(result, cal, args.cycle, 1, (args.t_from, args.t_to))
    write_run(rule_dir, rule, result.timeseries)
    paths = write_bound(bound, args.out, rule_dir)
    print(f"least fuel {bound.fuel_total_g:.1f} g ({bound.l_per_100km:.3f} L/100 km), SoC {bound.soc_initial:.3f} -> "
          f"{bound.soc[-1]:.3f}, DP in {bound.wall_s:.1f} s ({len(bound.t)} steps of {bound.step_s:g} s x "
          f"{bound.soc_points} SoC points of {bound.soc_step:g} x {bound.controls + 1} ISG torques)")
    print(f"rule-based HCU on the same cycle: {rule['fuel']['grams']:.1f} g ({rule['fuel']['l_per_100km']:.3f} L/100 km), "
          f"SoC {rule['soc']['start']:.3f} -> {rule['soc']['end']:.3f} (not SoC-balanced: see docs/results.md, Table 3 extended)")
    again = replay(bound)
    print(f"the optimum replayed in the closed loop (oracle HCU, REG1 blending): {again.fuel_g:.1f} g, SoC -> "
          f"{again.soc_end:.3f}; the DP to that SoC: {again.bound_at_soc_end_g:.1f} g; replay {again.gap_pct:+.2f} %")
    (args.out / "replay.json").write_text(json.dumps({"fuel_g": again.fuel_g, "soc_end": again.soc_end,
                                                      "bound_at_soc_end_g": again.bound_at_soc_end_g,
                                                      "gap_pct": again.gap_pct, "regen": again.regen}, indent=1) + "\n")
    for path in paths + [args.out / "replay.json"]:
        print(path)
    return 0


def cmd_compile(args) -> int:
    """Every entry point of the core compiled (or loaded) once, so that a plant or HCU process started
    afterwards loads machine code from the cache instead of compiling for tens of seconds first."""
    if not jit.ENABLED:
        print("isg-hil: the model runs as plain Python here: nothing to compile", file=sys.stderr)
        return 0
    seconds = sim.compile_core(config.load_calibration(args.ecus))
    print(f"isg-hil: model core ready in {seconds:.1f} s (numba cache {jit.cache_dir(jit.source_digest())})",
          file=sys.stderr)
    return 0


def cmd_fmu(args) -> int:
    from isg_hil.fmu import export

    if args.fmu_command == "export":
        path = export.export(args.out, args.ecus, args.variant, args.dt)
        problems = export.validate(path)
        if problems:
            raise export.FmuError(f"{path}: FMPy finds the exported FMU invalid: {problems[0]}")
        print(f"{path}: FMI 2.0 co-simulation, {len(export.parameters(config.load_calibration(args.ecus), args.variant))} "
              f"parameters, valid (FMPy); its map: {export.map_path_of(path)}")
        return 0
    problems = export.validate(args.fmu)
    for problem in problems:
        print(f"{args.fmu}: {problem.strip()}")
    if not problems:
        print(f"{args.fmu}: valid (FMPy)")
    return 1 if problems else 0


def cmd_benchmark(args) -> int:
    from isg_hil import benchmarks

    return benchmarks.main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="isg-hil", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="run a drive cycle offline, closed loop, as fast as possible")
    add_run_options(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<timestamp>)")
    p.add_argument("--quiet", action="store_true", help="print only the run directory")
    p.add_argument("--python", action="store_true",
                   help="run the model as plain Python (the same code, numba's NUMBA_DISABLE_JIT=1; about 100x slower)")
    p.add_argument("--hcu-knowledge", default="ours", metavar="ours|learn[:FILE]",
                   help="what the driver knows of the HCU's pedal map and regeneration (eq. 44-48): ours (default) or "
                        "learn (learned while driving, from the linear pedal or FILE's tables; writes "
                        "OUT/learned_hcu.toml)")

    p = sub.add_parser("plot", help="draw the figures of a run directory or of a trace")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR_OR_TRACE")
    p.add_argument("--out", type=Path, default=None, help="figure directory (default: the run directory)")
    p.add_argument("--baseline", type=Path, default=None, metavar="RUN_DIR_OR_TRACE",
                   help="a run to compare in the operating-point figure (e.g. --variant base13)")
    p.add_argument("--time-scale", type=_positive_float, default=None, metavar="K",
                   help="time scale a trace was recorded at (default: its summary.json, else 1)")
    p.add_argument("--format", action="append", choices=("png", "svg"), help="figure format (default png)")
    p = sub.add_parser("sweep", help="run the parameter variants of a sweep file; one summary row each")
    p.add_argument("file", type=Path, help="TOML: cycle, from_s, to_s, repeat and a [grid] (or [[points]])")
    p.add_argument("--out", type=Path, default=None, help="table, .csv or .parquet (default FILE.csv)")
    p.add_argument("--workers", type=_repeat, default=1, help="processes (default 1)")
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    p = sub.add_parser("study", help="studies over the compiled sweep")
    studies = p.add_subparsers(dest="study", required=True)
    q = studies.add_parser("lookahead", help="the best look-ahead time t_ad and number of look-ahead points N, per cycle")
    q.add_argument("--cycle", default=",".join(study_defaults.CYCLES), help="comma-separated cycles (default %(default)s)")
    q.add_argument("--t-ad", default=study_defaults.T_AD,
                   help="look-ahead times FROM:TO:STEP or A,B,C in s (default %(default)s)")
    q.add_argument("--steps", default=",".join(map(str, study_defaults.STEPS)),
                   help="numbers of look-ahead points N (default %(default)s)")
    q.add_argument("--regen", default=",".join(study_defaults.REGENS), help="regeneration modes (default %(default)s)")
    q.add_argument("--workers", type=_repeat, default=None, help="processes (default: one per CPU)")
    q.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    q.add_argument("--out", type=Path, required=True, help="directory for lookahead.csv, best.csv, best.md, lookahead.png")
    q = studies.add_parser("learning", help="how fast the driver learns our HCU's pedal map and regeneration "
                                            "(--hcu-knowledge learn), cycle after cycle")
    q.add_argument("--cycle", default="nedc", choices=sorted(CYCLES), help="drive cycle (default nedc)")
    q.add_argument("--cycles", type=_repeat, default=3, help="cycles driven while learning (default 3)")
    q.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    q.add_argument("--out", type=Path, required=True, help="directory for learning.csv and learning.md")
    p = sub.add_parser("optimal", help="the fuel lower bound of a cycle by dynamic programming, beside the rule-based HCU")
    p.add_argument("--cycle", default="nedc", choices=sorted(CYCLES), help="drive cycle (default nedc)")
    p.add_argument("--from", dest="t_from", type=_seconds, default=None, metavar="S", help="start of the segment (s)")
    p.add_argument("--to", dest="t_to", type=_seconds, default=None, metavar="S", help="end of the segment (s)")
    p.add_argument("--variant", default="torquesplit", help="only torquesplit (the hybrid)")
    p.add_argument("--soc", type=float, default=None, help="initial SoC (default bms.toml soc_initial)")
    p.add_argument("--terminal-soc", type=float, default=None, help="least SoC at the end (default: the initial SoC)")
    p.add_argument("--step", type=_positive_float, default=1.0, metavar="S", help="DP time step (default 1 s)")
    p.add_argument("--soc-step", type=_positive_float, default=0.0005, help="SoC grid step (default 0.0005 = 0.05 %%)")
    p.add_argument("--controls", type=_repeat, default=40, help="ISG torque steps between its limits (default 40)")
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    p.add_argument("--out", type=Path, required=True, help="directory for optimal.csv, summary.json, optimal.png")
    p = sub.add_parser("fmu", help="our plant as an FMI 2.0 co-simulation FMU: export it, validate an FMU")
    verbs = p.add_subparsers(dest="fmu_command", required=True)
    q = verbs.add_parser("export", help="build OUT.fmu of our plant (PythonFMU), checked by FMPy's validation")
    q.add_argument("out", type=Path, metavar="OUT.fmu")
    q.add_argument("--variant", default="torquesplit", choices=list(VARIANTS), help="vehicle variant (default torquesplit)")
    q.add_argument("--dt", type=_positive_float, default=0.001, metavar="SECONDS", help="plant step (default 0.001)")
    q.add_argument("--ecus", type=Path, default=None, help="calibration directory (default ecus/)")
    q = verbs.add_parser("validate", help="FMPy's validation of an FMU; exit status 1 with its problems")
    q.add_argument("fmu", type=Path, metavar="FMU")
    p = sub.add_parser("compile", help="compile the model core into numba's disk cache now, not at the start of a run")
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    p = sub.add_parser("benchmark", help="benchmarks: our figures next to baselines measured in the same run")
    p.add_argument("--quick", action="store_true", help="a short run (under a minute)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the figures as JSON")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE",
                   help="write the table as markdown into FILE, between its markers if it has them (BENCHMARKS.md)")
    p.add_argument("--only", choices=BENCHMARK_GROUPS,
                   default=None, help="run one group of figures (bench: the bus bench's CPU per simulated second)")
    parser.set_defaults(handlers={"simulate": cmd_simulate, "plot": cmd_plot, "benchmark": cmd_benchmark, "compile": cmd_compile, "sweep": cmd_sweep,
                                  "study": cmd_study, "optimal": cmd_optimal, "fmu": cmd_fmu,
                                  **bus_commands.add_parsers(sub, add_run_options, _positive_float, _seconds),
                                  **diagnose.add_parser(sub)})
    return parser


def _progress(quiet: bool):
    """A rich progress bar on a terminal; nothing otherwise."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(TextColumn("[bold]simulating"), BarColumn(), TextColumn("{task.percentage:>5.1f} %"),
                   TimeRemainingColumn(), transient=True)
    task = bar.add_task("run", total=1.0)
    return bar, (lambda fraction: bar.update(task, completed=fraction))


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.python and jit.ENABLED:
        return _rerun_as_python()
    cal, opts, cycle, out = prepare_run(args)
    cal = hcu_knowledge(cal, args.hcu_knowledge, offline=True)
    from isg_hil.fmu.plant_fmu import open_plant_fmu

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


def cmd_plot(args: argparse.Namespace) -> int:
    for path in plot_run(args.run_dir, args.out, tuple(args.format or ["png"]), args.baseline, args.time_scale):
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handlers[args.command](args)
    except (UserError, *USER_ERRORS) as exc:
        print(f"isg-hil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("isg-hil: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:            # `isg-hil trace decode T.log | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
