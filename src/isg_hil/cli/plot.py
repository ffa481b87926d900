"""`isg-hil plot`: the figures of a run directory or of a trace."""

from __future__ import annotations

from pathlib import Path

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("plot", help="draw the figures of a run directory or of a trace")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR_OR_TRACE")
    p.add_argument("--out", type=Path, default=None, help="figure directory (default: the run directory)")
    p.add_argument("--baseline", type=Path, default=None, metavar="RUN_DIR_OR_TRACE",
                   help="a run to compare in the operating-point figure (e.g. --variant base13)")
    p.add_argument("--time-scale", type=options.positive_float, default=None, metavar="K",
                   help="time scale a trace was recorded at (default: its summary.json, else 1)")
    p.add_argument("--format", action="append", choices=("png", "svg"), help="figure format (default png)")
    p.set_defaults(func=plot)


def plot(args) -> int:
    from isg_hil.plot import plot_run

    for path in plot_run(args.run_dir, args.out, tuple(args.format or ["png"]), args.baseline, args.time_scale):
        print(path)
    return 0
