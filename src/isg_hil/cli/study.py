"""`isg-hil study lookahead|learning`: studies over the compiled model (`isg_hil.studies`)."""

from __future__ import annotations

from pathlib import Path

from isg_hil.cli import options
from isg_hil.errors import UserError
from isg_hil.cycles import CYCLES
from isg_hil.studies import lookahead as la


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("study", help="studies over the compiled sweep")
    studies = p.add_subparsers(dest="study", required=True)
    q = studies.add_parser("lookahead", help="the best look-ahead time t_ad and number of look-ahead points N, per cycle")
    q.add_argument("--cycle", default=",".join(la.CYCLES), help="comma-separated cycles (default %(default)s)")
    q.add_argument("--t-ad", default=la.T_AD, help="look-ahead times FROM:TO:STEP or A,B,C in s (default %(default)s)")
    q.add_argument("--steps", default=",".join(map(str, la.STEPS)),
                   help="numbers of look-ahead points N (default %(default)s)")
    q.add_argument("--regen", default=",".join(la.REGENS), help="regeneration modes (default %(default)s)")
    q.add_argument("--workers", type=options.repeat, default=None, help="processes (default: one per CPU)")
    options.add_ecus(q)
    q.add_argument("--out", type=Path, required=True, help="directory for lookahead.csv, best.csv, best.md, lookahead.png")
    q.set_defaults(func=lookahead)
    q = studies.add_parser("learning", help="how fast the driver learns our HCU's pedal map and regeneration "
                                            "(--hcu-knowledge learn), cycle after cycle")
    q.add_argument("--cycle", default="nedc", choices=sorted(CYCLES), help="drive cycle (default nedc)")
    q.add_argument("--cycles", type=options.repeat, default=3, help="cycles driven while learning (default 3)")
    options.add_ecus(q)
    q.add_argument("--out", type=Path, required=True, help="directory for learning.csv and learning.md")
    q.set_defaults(func=learning)


def learning(args) -> int:
    """The learning driver against our HCU, cycle after cycle (`studies/learning.py`)."""
    from isg_hil.studies import learning

    rows = learning.run_study(args.cycle, args.cycles, args.ecus)
    paths = learning.write_outputs(rows, args.cycle, args.out)
    print(learning.markdown(rows, args.cycle), end="")
    for path in paths:
        print(path)
    return 0


def lookahead(args) -> int:
    """The grid of the look-ahead study, its table, choices and figure (`studies/lookahead.py`)."""
    import os
    import time
    from concurrent.futures import ProcessPoolExecutor

    from isg_hil.options import REGEN_MODES
    from isg_hil.studies.lookahead_figure import draw

    cycles = la.parse_list(args.cycle, "--cycle")
    unknown = [c for c in cycles if c not in CYCLES]
    if unknown:
        raise UserError(f"--cycle: unknown cycle '{unknown[0]}' (known: {', '.join(sorted(CYCLES))})")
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
