"""`isg-hil plant`: the plant process alone on a bus; an HCU joins the same bus by itself."""

from __future__ import annotations

from contextlib import ExitStack

from isg_hil.cli import options


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("plant", help="the plant process on a bus (waits for an HCU)")
    options.add_run(p)
    options.add_bus(p)
    options.add_bench(p)
    p.set_defaults(func=plant)


def plant(args) -> int:
    from isg_hil.cli.common import say
    from isg_hil.bus.embedded import embedded_port
    from isg_hil.cli.bench import finish, plant_session

    with ExitStack() as stack:
        process, handle, out, stop = plant_session(args, stack, embedded_port())
        say(f"plant on {handle.where()}, waiting for an HCU (isg-hil hcu)")
        result = process.run()
        finish(args, process, result, out, {})
    return 130 if stop else 0
