"""`isg-hil run`: the plant here and the HCU as a child process, on one bus."""

from __future__ import annotations

import argparse
import os
from contextlib import ExitStack

from isg_hil.cli import options
from isg_hil.realtime.schedclass import SchedulingClass, SchedulingClassError, parse_scheduling_class
from isg_hil.bus.embedded import HCU_VIA


def scheduling_class(text: str) -> SchedulingClass:
    try:
        return parse_scheduling_class(text)
    except SchedulingClassError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--hcu-priority ")) from None


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("run", help="plant and HCU as two processes on one bus (embedded bus without vcan0)")
    options.add_run(p)
    options.add_bus(p)
    options.add_bench(p)
    p.add_argument("--hcu-cmd", default=None, metavar="COMMAND",
                   help="run this HCU instead of ours; it gets CAN_INTERFACE, CAN_CHANNEL (CAN_CONFIG) and "
                        "ISG_HIL_TIME_SCALE")
    p.add_argument("--hcu-via", default="embedded", choices=HCU_VIA,
                   help="how the HCU joins the embedded bus: embedded (this package's python-can interface; "
                        "default) or socketcand (python-can's own client: an HCU without isg-hil)")
    p.add_argument("--hcu-priority", type=scheduling_class, default=SchedulingClass(), metavar="CLASS",
                   help="scheduling class of the HCU process: other (default: as it starts; ours asks for "
                        "SCHED_FIFO 10 itself), fifo:N or rr:N (fifo:10 = the bench's own class)")
    p.set_defaults(func=run)


def run(args) -> int:
    from isg_hil.cli.common import say
    from isg_hil.bus.embedded import embedded_port, port_is_free
    from isg_hil.cli.bench import finish, plant_session, read_hcu_dtcs
    from isg_hil.realtime.cpu import CpuClock
    from isg_hil.realtime.freeze import FreezeProbes
    from isg_hil.realtime.memory import PERIOD_S as MEMORY_PERIOD_S
    from isg_hil.realtime.memory import memory_summary
    from isg_hil.realtime.schedstat import SAMPLE_PERIOD_S, counted_wait_ms, in_simulated_time
    from isg_hil.realtime.watch import WatchProcess
    from isg_hil.shell.run import HcuProcess, hcu_command, our_hcu_command

    with ExitStack() as stack:
        command = hcu_command(args.hcu_cmd, our_hcu_command(args.variant, args.regen, args.time_scale,
                                                            args.dbc, args.ecus, args.strategy))
        started = []

        def start_hcu(handle, out):               # as soon as the bus is up: the HCU starts while the plant loads
            env = {**handle.environment, "ISG_HIL_TIME_SCALE": repr(args.time_scale)}
            started.append(HcuProcess(command, env, out / "hcu.log", args.hcu_priority))
            stack.callback(started[0].stop)

        # the well-known port when it is free, so that `isg-hil diag` and `isg-hil hcu` find this bus
        plant, handle, out, stop = plant_session(args, stack, embedded_port() if port_is_free(embedded_port()) else 0,
                                                 start_hcu)
        hcu = started[0]
        plant.hcu_pid = hcu.pid
        plant.watch = hcu.died
        plant.cpu = CpuClock({"hcu": hcu.pid, **({"relay": handle.relay_pid} if handle.relay_pid else {})})
        waited = {"hcu": hcu.pid, **({"relay": handle.relay_pid} if handle.relay_pid else {})}
        # a sample counts when a thread waited two HCU cycles of wall time in it (at most half a sample):
        # a shorter wait cannot starve a receiver, and a loaded host gives every process short ones
        two_cycles_ms = 2.0 * plant.opts.cycle_s / args.time_scale * 1e3
        min_wait_ms = counted_wait_ms(two_cycles_ms)
        watcher = WatchProcess(out / "watch.json", waited, {"plant": os.getpid(), **waited}, SAMPLE_PERIOD_S,
                               min_wait_ms)
        stack.callback(watcher.stop)
        freezes = FreezeProbes(out, two_cycles_ms)
        stack.callback(freezes.stop)
        say(f"plant on {handle.where()}, HCU pid {hcu.pid}")
        result = plant.run()
        hcu_dtcs = read_hcu_dtcs(handle.config, plant.contract) if hcu.died() is None else None
        seen = watcher.stop()
        froze = freezes.stop()
        exit_code = hcu.stop()
        first_cycle_s = plant.cycle.duration_s / args.repeat if args.repeat > 1 else None
        finish(args, plant, result, out, {
            "hcu_command": command, "hcu_exit_code": exit_code, "hcu_priority": str(args.hcu_priority),
            **({"hcu_dtcs": hcu_dtcs} if hcu_dtcs is not None else {}),
            "memory": memory_summary(seen.get("memory", {}), MEMORY_PERIOD_S, plant.started_wall, args.time_scale,
                                     first_cycle_s, plant.ended_wall),
            **{f"{name}_cpu_waits": in_simulated_time(episodes, plant.started_wall, args.time_scale)
               for name, episodes in seen.get("waits", {}).items()},
            **({"machine_freezes": in_simulated_time(froze, plant.started_wall, args.time_scale)}
               if freezes.running else {})})
    return 130 if stop else 0
