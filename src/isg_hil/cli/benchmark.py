"""`isg-hil benchmark`: our figures next to baselines measured in the same run (`isg_hil.benchmarks`)."""

from __future__ import annotations

from pathlib import Path


def add_subparser(subparsers) -> None:
    from isg_hil.benchmarks import GROUPS

    p = subparsers.add_parser("benchmark", help="benchmarks: our figures next to baselines measured in the same run")
    p.add_argument("--quick", action="store_true", help="a short run (under a minute)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the figures as JSON")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE",
                   help="write the table as markdown into FILE, between its markers if it has them (BENCHMARKS.md)")
    p.add_argument("--only", choices=GROUPS, default=None,
                   help="run one group of figures (bench: the bus bench's CPU per simulated second)")
    p.set_defaults(func=benchmark)


def benchmark(args) -> int:
    from isg_hil import benchmarks

    return benchmarks.main(args)
