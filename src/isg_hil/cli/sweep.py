"""`isg-hil sweep`: the parameter variants of a sweep file, one summary row each."""

from __future__ import annotations

from pathlib import Path

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="run the parameter variants of a sweep file; one summary row each")
    p.add_argument("file", type=Path, help="TOML: cycle, from_s, to_s, repeat and a [grid] (or [[points]])")
    p.add_argument("--out", type=Path, default=None, help="table, .csv or .parquet (default FILE.csv)")
    p.add_argument("--workers", type=options.repeat, default=1, help="processes (default 1)")
    options.add_ecus(p)
    p.set_defaults(func=sweep)


def sweep(args) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from isg_hil import sweeps

    spec = sweeps.load_sweep_file(args.file)
    executor = ProcessPoolExecutor(args.workers) if args.workers > 1 else None
    try:
        rows = sweeps.sweep(spec["grid"], spec["cycle"], spec["repeat"], spec["t_from"], spec["t_to"], executor,
                            args.ecus)
    finally:
        if executor is not None:
            executor.shutdown()
    out = args.out or Path(args.file).with_suffix(".csv")
    sweeps.write_table(rows, out)
    print(out)
    return 0
