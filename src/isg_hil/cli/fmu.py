"""`isg-hil fmu export|validate`: our plant as an FMI 2.0 co-simulation FMU; FMPy's check of any FMU."""

from __future__ import annotations

from pathlib import Path

from isg_hil.cli import options
from isg_hil.options import VARIANTS


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("fmu", help="our plant as an FMI 2.0 co-simulation FMU: export it, validate an FMU")
    verbs = p.add_subparsers(dest="fmu_command", required=True)
    q = verbs.add_parser("export", help="build OUT.fmu of our plant (PythonFMU), checked by FMPy's validation")
    q.add_argument("out", type=Path, metavar="OUT.fmu")
    q.add_argument("--variant", default="torquesplit", choices=list(VARIANTS), help="vehicle variant (default torquesplit)")
    q.add_argument("--dt", type=options.positive_float, default=0.001, metavar="SECONDS", help="plant step (default 0.001)")
    options.add_ecus(q)
    q.set_defaults(func=export)
    q = verbs.add_parser("validate", help="FMPy's validation of an FMU; exit status 1 with its problems")
    q.add_argument("fmu", type=Path, metavar="FMU")
    q.set_defaults(func=validate)


def export(args) -> int:
    from isg_hil import config
    from isg_hil.fmu import export

    path = export.export(args.out, args.ecus, args.variant, args.dt)
    problems = export.validate(path)
    if problems:
        raise export.FmuError(f"{path}: FMPy finds the exported FMU invalid: {problems[0]}")
    print(f"{path}: FMI 2.0 co-simulation, {len(export.parameters(config.load_calibration(args.ecus), args.variant))} "
          f"parameters, valid (FMPy); its map: {export.map_path_of(path)}")
    return 0


def validate(args) -> int:
    from isg_hil.fmu import export

    problems = export.validate(args.fmu)
    for problem in problems:
        print(f"{args.fmu}: {problem.strip()}")
    if not problems:
        print(f"{args.fmu}: valid (FMPy)")
    return 1 if problems else 0
