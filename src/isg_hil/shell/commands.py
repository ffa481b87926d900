"""The bus commands of `isg-hil`: `plant`, `hcu`, `run` and `trace decode|stats`."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import can

from isg_hil import config, jit, sim
from isg_hil.bus.codec import BusContract
from isg_hil.bus.embedded import embedded_port, port_is_free
from isg_hil.bus.selection import describe, open_bus
from isg_hil.bus.trace import TraceWriter, convert_trace, decode_frames, decode_to_csv, is_mf4, mf4_support, trace_stats
from isg_hil.options import REGEN_MODES, VARIANTS, RunOptions
from isg_hil.run_inputs import add_strategy_option, with_strategy
from isg_hil.realtime.memory import PERIOD_S as MEMORY_PERIOD_S
from isg_hil.realtime.memory import memory_summary
from isg_hil.realtime.schedstat import SAMPLE_PERIOD_S, counted_wait_ms, in_simulated_time
from isg_hil.realtime.watch import WatchProcess
from isg_hil.realtime.schedclass import SchedulingClass, SchedulingClassError, parse_scheduling_class
from isg_hil.run_inputs import hcu_knowledge, prepare_run, seed_learning, write_learned_hcu
from isg_hil.rundir import print_summary, summary_of, write_run
from isg_hil.shell.common import ShellError, StopFlag
from isg_hil.fmu.plant_fmu import open_plant_fmu
from isg_hil.shell.faults import FaultInjector, FaultSchedule, parse_fault_spec
from isg_hil.shell.hcu import BusLost, HcuNode
from isg_hil.realtime.cpu import CpuClock
from isg_hil.realtime.freeze import FreezeProbes
from isg_hil.realtime.loop import kept_time, missed_pct
from isg_hil.shell.overruns import explain_safe_states
from isg_hil.shell.plant import PlantProcess, RealtimeOptions
from isg_hil.shell.run import HCU_VIA, HcuProcess, bring_up_bus, hcu_command, join_bus, our_hcu_command


def add_bus_options(p: argparse.ArgumentParser, time_scale_type) -> None:
    p.add_argument("--interface", default=None,
                   help="python-can interface (default: python-can's config, else socketcan on vcan0 if it "
                        "exists, else the embedded bus; 'embedded' forces it)")
    p.add_argument("--channel", default=None, help="python-can channel (e.g. vcan0)")
    p.add_argument("--dbc", type=Path, default=None, help="bus contract (default dbc/isg_hybrid.dbc)")
    p.add_argument("--time-scale", type=time_scale_type, default=1.0, metavar="K",
                   help="run K times faster than wall time (default 1)")


def add_bench_options(p: argparse.ArgumentParser, seconds_type) -> None:
    p.add_argument("--trace", type=Path, default=None, help="candump -L trace of every frame (default OUT/trace.log)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<timestamp>)")
    p.add_argument("--hcu-wait", type=seconds_type, default=30.0, metavar="S",
                   help="wall seconds to wait for the HCU's first frames (default 30)")
    p.add_argument("--no-ui", action="store_true",
                   help="no live dashboard (it is shown only on a terminal anyway); one line per phase on stderr")
    p.add_argument("--mf4", action="store_true",
                   help="also write OUT/trace.mf4 and OUT/timeseries.mf4 (the plant's and the DBC's decoded physical "
                        "signals, with units) for MDF viewers; needs the mf4 extra")
    p.add_argument("--fault", action="append", default=[], metavar="KIND[:MESSAGE]@FROM[-TO]",
                   help="inject a fault of the harness's injector at simulated seconds FROM (to TO), e.g. "
                        "drop:BMS_Status@20-25 (a silent BMS) or contactor_open@30; repeatable")
    p.add_argument("--hcu-knowledge", default="ours", metavar="ours|learn[:FILE]|linear|FILE",
                   help="what the driver assumes of the HCU's pedal map and regeneration torques (eq. 44-48): "
                        "ours (ecus/hcu.toml; default), learn (learned while driving from the linear pedal, or "
                        "from FILE's tables; written to OUT/learned_hcu.toml), linear (eq. 45, nothing known) or an HCU description "
                        "file (harness/README.md), e.g. a learned_hcu.toml")




def _warn(text: str) -> None:
    print(f"isg-hil: warning: {text}", file=sys.stderr, flush=True)


def _say(args, text: str) -> None:
    print(f"isg-hil: {text}", file=sys.stderr, flush=True)


def _finish(args, plant: PlantProcess, result: sim.RunResult, out: Path, extra: dict) -> None:
    if getattr(plant, "dashboard", None) is not None:
        plant.dashboard.close()          # before the summary is printed below it
    bus = {**plant.bus_summary(), "hcu_knowledge": str(args.hcu_knowledge), **extra}
    if plant.injector is not None:
        bus["faults"] = plant.injector.report()
    more = {}
    if plant.plant_fmu is not None:
        more["plant"] = {"fmu": str(args.plant_fmu), "map": str(args.fmu_map),
                         "outputs_not_given": plant.plant_fmu.missing_outputs}
    bus["safe_state_causes"] = explain_safe_states(bus["safe_state_events"], bus["bench_stalls"],
                                                   bus.get("relay_cpu_waits", []), bus.get("hcu_cpu_waits", []),
                                                   plant.opts.cycle_s, args.time_scale,
                                                   float(result.v.size) * plant.opts.cycle_s,
                                                   machine_freezes=bus.get("machine_freezes", []))
    summary = summary_of(result, plant.cal, args.cycle, args.repeat, (args.t_from, args.t_to),
                         completed=result.v.size == len(plant.cycle.speed_m_s), bus=bus, **more)
    write_run(out, summary, result.timeseries)
    if plant.cal.driver.learn.enabled:
        _say(args, f"the driver's knowledge of the HCU: {write_learned_hcu(out, plant.cal, plant.state, 'on the bus')}")
    if args.mf4:
        _write_mf4(plant, out, result)
    print_summary(out, summary)
    if plant.failure is not None:
        raise ShellError(f"{plant.failure} (the run up to there and its trace are in {out})")
    if bus.get("loop") and not kept_time(bus["loop"]):
        _warn(f"the plant did not keep {args.time_scale:g}x on this machine: {missed_pct(bus['loop']):.0f} % of its "
              f"wakes came a plant step or more late (worst {bus['loop']['jitter_us_max'] / 1e3:.0f} ms); its timeouts "
              "are the bench's, not the HCU's: run at a lower --time-scale")


def _write_mf4(plant: PlantProcess, out: Path, result: sim.RunResult) -> None:
    """trace.mf4 (unless the trace is one already) and timeseries.mf4 beside the run's other files."""
    plant.trace.close()                       # complete on disk (an .mf4 trace is written now)
    trace = plant.trace.path
    if not is_mf4(trace):
        convert_trace(trace, out / "trace.mf4", _warn)
        trace = out / "trace.mf4"
    channels = mf4_support().timeseries_mf4(out / "timeseries.mf4", sim.TIMESERIES_COLUMNS, result.timeseries, trace,
                                            plant.contract.path, plant.started_wall, plant.realtime.time_scale)
    _say(None, f"{trace} and {out / 'timeseries.mf4'} ({channels} channels)")


def _spin_s() -> float:
    """ISG_HIL_SPIN_US: spin this long before each deadline (0 by default; `isg-hil benchmark` measures it)."""
    text = os.environ.get("ISG_HIL_SPIN_US", "0")
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0 <= value <= 1000:
        raise ShellError(f"ISG_HIL_SPIN_US={text!r}: must be a number of microseconds in [0, 1000]")
    return value * 1e-6


def _plant_session(args, stack: ExitStack, port: int):
    """Check every input, then bring up the bus and the trace; all are closed by `stack`."""
    contract = BusContract(args.dbc)
    cal, opts, cycle, out = prepare_run(args)
    cal = hcu_knowledge(cal, args.hcu_knowledge)
    if args.mf4 or (args.trace is not None and is_mf4(args.trace)):
        mf4_support()                                 # before anything starts: one line, not a traceback at the end
    faults = [parse_fault_spec(text) for text in args.fault]
    for scheduled in faults:
        scheduled.fault.check(contract)               # one line now, not at the fault's time
    plant_fmu = open_plant_fmu(args.plant_fmu, args.fmu_map, opts.dt)     # before the bus: a bad FMU is one line
    if plant_fmu is not None:
        stack.callback(plant_fmu.close)
    stop = StopFlag().install()
    handle = bring_up_bus(stack, args.interface, args.channel, port, getattr(args, "hcu_via", "embedded"))
    bus = open_bus(handle.config)
    stack.callback(bus.shutdown)
    is_socketcan = handle.config["interface"] == "socketcan"
    trace = TraceWriter(args.trace or out / "trace.log", channel=str(handle.config["channel"]) if is_socketcan else "can0")
    stack.callback(trace.close)
    plant = PlantProcess(bus, handle.config, contract, cal, cycle, opts,
                         RealtimeOptions(time_scale=args.time_scale, hcu_wait_s=args.hcu_wait,
                                         spin_s=_spin_s()), trace, stop)
    seed_learning(cal, plant.state, args.hcu_knowledge)
    if faults:
        plant.injector = FaultInjector(contract, args.time_scale)
        plant.on_cycle = FaultSchedule(plant.injector, faults).poll
    if plant_fmu is not None:
        plant.plant_fmu = plant_fmu
        plant_fmu.sync(plant.records.state)           # the run starts from the FMU's state
    if not args.no_ui and sys.stdout.isatty():
        from isg_hil.shell.dashboard import Dashboard

        plant.dashboard = dashboard = Dashboard()
        stack.callback(dashboard.close)
        plant.on_snapshot = dashboard.update
    return plant, handle, out, stop


def cmd_plant(args) -> int:
    """The plant process alone; an HCU joins the same bus by itself."""
    with ExitStack() as stack:
        plant, handle, out, stop = _plant_session(args, stack, embedded_port())
        _say(args, f"plant on {handle.where()}, waiting for an HCU (isg-hil hcu)")
        result = plant.run()
        _finish(args, plant, result, out, {})
    return 130 if stop else 0


def cmd_run(args) -> int:
    """Plant here, the HCU as a child process, on one bus."""
    with ExitStack() as stack:
        # the well-known port when it is free, so that `isg-hil diag` and `isg-hil hcu` find this bus
        plant, handle, out, stop = _plant_session(args, stack, embedded_port() if port_is_free(embedded_port()) else 0)
        command = hcu_command(args.hcu_cmd, our_hcu_command(args.variant, args.regen, args.time_scale,
                                                            args.dbc, args.ecus, args.strategy))
        env = {**handle.environment, "ISG_HIL_TIME_SCALE": repr(args.time_scale)}
        hcu = HcuProcess(command, env, out / "hcu.log", args.hcu_priority)
        stack.callback(hcu.stop)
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
        _say(args, f"plant on {handle.where()}, HCU pid {hcu.pid}")
        result = plant.run()
        hcu_dtcs = read_hcu_dtcs(handle.config, plant.contract) if hcu.died() is None else None
        seen = watcher.stop()
        froze = freezes.stop()
        exit_code = hcu.stop()
        first_cycle_s = plant.cycle.duration_s / args.repeat if args.repeat > 1 else None
        _finish(args, plant, result, out, {
            "hcu_command": command, "hcu_exit_code": exit_code, "hcu_priority": str(args.hcu_priority),
            **({"hcu_dtcs": hcu_dtcs} if hcu_dtcs is not None else {}),
            "memory": memory_summary(seen.get("memory", {}), MEMORY_PERIOD_S, plant.started_wall, args.time_scale,
                                     first_cycle_s, plant.ended_wall),
            **{f"{name}_cpu_waits": in_simulated_time(episodes, plant.started_wall, args.time_scale)
               for name, episodes in seen.get("waits", {}).items()},
            **({"machine_freezes": in_simulated_time(froze, plant.started_wall, args.time_scale)}
               if freezes.running else {})})
    return 130 if stop else 0


def read_hcu_dtcs(bus_config: dict, contract: BusContract) -> dict:
    """The DTCs the HCU holds at the end of a run, read over UDS like a tester (0x19 0x02 0xFF)."""
    from isg_hil.diag.dtc import format_dtc, status_words
    from isg_hil.diag.tester import UdsTester

    if contract.diagnostics is None:
        return {"error": "the DBC has no diagnostic messages"}
    bus = open_bus(bus_config)
    try:
        with UdsTester(bus, contract.diagnostics, request_timeout_s=2.0) as tester:
            return {"dtcs": [{"dtc": format_dtc(n), "status": s, "bits": status_words(s)} for n, s in tester.dtcs()]}
    except Exception as exc:  # an HCU without UDS, or one that does not answer: said in the summary
        return {"error": f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no answer'}"}
    finally:
        bus.shutdown()


def hcu_time_scale(given: float | None) -> float:
    """--time-scale, else ISG_HIL_TIME_SCALE (what `run --hcu-cmd` and the harness set), else 1."""
    if given is not None:
        return given
    text = os.environ.get("ISG_HIL_TIME_SCALE")
    if text is None:
        return 1.0
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ShellError(f"ISG_HIL_TIME_SCALE={text!r}: must be a number > 0")
    return value


def cmd_hcu(args) -> int:
    """Our HCU strategy as its own process."""
    stop = StopFlag().install()          # first: a SIGTERM during start-up still ends cleanly
    cal = with_strategy(config.load_calibration(args.ecus), args.strategy)
    contract = BusContract(args.dbc)
    opts = RunOptions(regen=args.regen, variant=args.variant)
    strategy = sim.Hcu(cal, opts)
    time_scale = hcu_time_scale(args.time_scale)
    from isg_hil.diag.ecu import DiagnosticServer       # here: udsoncan and can-isotp load for the HCU only

    diag_settings = config.load_table(args.ecus, "hcu", "diagnostics", config.HcuDiagnostics)
    memory_path = fault_memory_path(args.fault_memory)
    bus, bus_config = join_bus(args.interface, args.channel)
    node = HcuNode(bus, contract, strategy, opts.cycle_s, time_scale, stop=stop)
    if contract.diagnostics is not None:
        node.diag = DiagnosticServer(contract, diag_settings, memory_path, node.send_diagnostic, cal.hcu.strategy)
        for warning in node.diag.warnings:
            print(f"hcu: {warning}", file=sys.stderr)
    ids = contract.diagnostics
    uds = (f"UDS 0x{ids.request:03X}/0x{ids.response:03X}, fault memory {memory_path or 'in RAM only'}"
           if ids is not None else "no UDS (the DBC has no diagnostic messages)")
    print(f"hcu: on {describe(bus_config)}, variant {args.variant}, regen {strategy.regen_mode}, "
          f"torque split {cal.hcu.strategy}, {uds}, "
          f"time scale {time_scale:g}, {jit.LOOP} model", file=sys.stderr, flush=True)
    code = 0
    try:
        node.run()
    except BusLost as exc:
        print(f"hcu: {exc}", file=sys.stderr)
        code = 3
    finally:
        if node.diag is not None:
            node.diag.close()                  # the fault memory on disk before the process ends
        try:
            bus.shutdown()
        except Exception:  # the connection is already gone: finish python-can's own bookkeeping only
            can.BusABC.shutdown(bus)
        print(node.report(), file=sys.stderr, flush=True)
    return code


def fault_memory_path(given: str | None) -> Path | None:
    """--fault-memory PATH, 'none' (RAM only), else `$ISG_HIL_HCU_MEMORY` or the user's state directory."""
    from isg_hil.diag.memory_file import default_memory_path

    if given is None:
        return default_memory_path()
    return None if given.lower() == "none" else Path(given)


def cmd_trace(args) -> int:
    command = args.trace_command
    if command == "convert":
        n = convert_trace(args.source, args.target, _warn)
        _say(args, f"{n} frames: {args.source} -> {args.target}")
        return 0
    contract = BusContract(args.dbc)
    if command == "decode":
        if args.csv is not None:
            rows = decode_to_csv(args.file, contract, args.csv, _warn)
            _say(args, f"{rows} signal values -> {args.csv}")
            return 0
        for t, name, signals in decode_frames(args.file, contract, _warn):
            text = " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in signals.items())
            print(f"{t:.6f} {name or 'unknown'} {text}")
        return 0
    if command == "diff":
        from isg_hil.bus.compare import compare
        from isg_hil.shell.replay import frames_of

        a, b = frames_of(args.first, contract, _warn), frames_of(args.second, contract, _warn)
        scale = args.time_scale or _recorded_time_scale(args.first)
        diffs = compare(contract, a, b, scale, args.skip, args.slack, dict(args.tol), args.allow,
                        messages=contract.commands + contract.status)
        if not any(d.compared for d in diffs):
            raise ShellError(f"{args.first} and {args.second} have no DBC message in common to compare")
        return 1 if _print_diffs(f"{args.first} vs {args.second}", diffs, args.json) else 0
    if command == "plot":
        from isg_hil.plot import plot_trace_signals

        scale = args.time_scale or _recorded_time_scale(args.file)
        path = plot_trace_signals(args.file, contract, args.signals, args.out, scale, _warn)
        print(path)
        return 0
    stats = trace_stats(args.file, contract, _warn)
    if args.json:
        print(json.dumps(stats, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=str(args.file))
    for col in ("message", "frames", "period median ms", "period p99 ms", "DBC cycle ms", "CRC errors"):
        table.add_column(col, justify="left" if col == "message" else "right")
    ms = lambda x: "-" if x is None else f"{x * 1000:.3f}"
    for name, s in sorted(stats.items()):
        table.add_row(name, str(s["frames"]), ms(s["period_s_median"]), ms(s["period_s_p99"]),
                      ms(s["cycle_time_s"]), str(s["crc_errors"]))
    Console().print(table)
    return 0


def _share(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a share in [0, 1), got {text!r}")
    return value


def _tolerance(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        tol = float(value)
    except ValueError:
        tol = -1.0
    if not sep or not name or tol < 0:
        raise argparse.ArgumentTypeError(f"expected SIGNAL=TOLERANCE (>= 0), got {text!r}")
    return name, tol


def _recorded_time_scale(trace: Path) -> float:
    """The time scale of the run that wrote `trace` (its summary.json), else 1."""
    try:
        return float(json.loads((trace.parent / "summary.json").read_text())["bus"]["time_scale"])
    except (OSError, ValueError, KeyError, TypeError):
        return 1.0


def cmd_replay(args) -> int:
    """Feed a trace's plant-side frames to an HCU; compare its commands with the recorded ones."""
    from isg_hil.shell.replay import compare, from_hcu_start, load_frames, replay

    contract = BusContract(args.dbc)
    status, recorded = load_frames(args.trace, contract, _warn)
    known = {b.signal for c in contract.commands for b in c.bindings}
    unknown = sorted(set(dict(args.tol)) - known)
    if unknown:
        raise ShellError(f"--tol: {unknown[0]} is not a command signal of {contract.path}")
    out = args.out or args.trace.parent
    scale = args.time_scale or _recorded_time_scale(args.trace)
    longest_cycle = max(c.cycle_s for c in contract.status)
    status, recorded = from_hcu_start(status, recorded, (longest_cycle + 0.01) / scale)
    stop = StopFlag().install()
    with ExitStack() as stack:
        handle = bring_up_bus(stack, args.interface, args.channel, 0)
        bus = open_bus(handle.config)
        stack.callback(bus.shutdown)
        command = hcu_command(args.hcu_cmd, our_hcu_command(args.variant, args.regen, scale, args.dbc, None))
        hcu = HcuProcess(command, {**handle.environment, "ISG_HIL_TIME_SCALE": repr(scale)},
                         Path(out) / "replay-hcu.log")
        stack.callback(hcu.stop)
        if args.hcu_cmd is None:              # ours says when it is on the bus (it loads its compiled model first)
            hcu.wait_ready(30.0)
        time.sleep(0.5)                       # let the HCU join (and start its clock) before the first frame
        _say(args, f"replaying {len(status)} status frames of {args.trace} ({status[-1][0]:.1f} s wall, "
                   f"recorded at time scale {scale:g}) to HCU pid {hcu.pid}")
        replayed = replay(bus, status, stop, hcu.died)
    diffs = compare(contract, recorded, replayed, scale, args.skip, args.slack, dict(args.tol), args.allow)
    if not any(d.compared for d in diffs):
        raise ShellError("the HCU sent no command frames during the replay (see replay-hcu.log)")
    failed = _print_diffs(f"replay of {args.trace}", diffs, args.json)
    return 130 if stop else (1 if failed else 0)


def _print_diffs(title: str, diffs, as_json: bool) -> int:
    """Print a signal-by-signal comparison; returns the number of signals that differ."""
    from rich.console import Console
    from rich.table import Table

    failed = [d for d in diffs if not d.ok]
    if as_json:
        print(json.dumps([d.__dict__ | {"ok": d.ok} for d in diffs], indent=2))
        return len(failed)
    table = Table(title=f"{title}: {len(failed)} of {len(diffs)} signals differ")
    for col in ("message", "signal", "compared", "mismatched", "worst", "tolerance", "first mismatch s"):
        table.add_column(col, justify="left" if col in ("message", "signal") else "right")
    for d in diffs:
        mismatched = f"[red]{d.mismatched}[/]" if not d.ok else str(d.mismatched)
        table.add_row(d.message, d.signal, str(d.compared), mismatched, f"{d.worst:.4g}", f"{d.tolerance:.4g}",
                      "-" if d.first_mismatch_s is None else f"{d.first_mismatch_s:.2f}")
    Console().print(table)
    return len(failed)


def _scheduling_class(text: str) -> SchedulingClass:
    try:
        return parse_scheduling_class(text)
    except SchedulingClassError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--hcu-priority ")) from None


def add_parsers(sub, add_run_options, positive_float, seconds) -> dict:
    """Register the bus commands; returns {name: handler}."""
    p = sub.add_parser("plant", help="the plant process on a bus (waits for an HCU)")
    add_run_options(p)
    add_bus_options(p, positive_float)
    add_bench_options(p, seconds)

    p = sub.add_parser("run", help="plant and HCU as two processes on one bus (embedded bus without vcan0)")
    add_run_options(p)
    add_bus_options(p, positive_float)
    add_bench_options(p, seconds)
    p.add_argument("--hcu-cmd", default=None, metavar="COMMAND",
                   help="run this HCU instead of ours; it gets CAN_INTERFACE, CAN_CHANNEL (CAN_CONFIG) and "
                        "ISG_HIL_TIME_SCALE")
    p.add_argument("--hcu-via", default="embedded", choices=HCU_VIA,
                   help="how the HCU joins the embedded bus: embedded (this package's python-can interface; "
                        "default) or socketcand (python-can's own client: an HCU without isg-hil)")
    p.add_argument("--hcu-priority", type=_scheduling_class, default=SchedulingClass(), metavar="CLASS",
                   help="scheduling class of the HCU process: other (default: as it starts; ours asks for "
                        "SCHED_FIFO 10 itself), fifo:N or rr:N (fifo:10 = the bench's own class)")

    p = sub.add_parser("hcu", help="our HCU strategy as its own process on a bus")
    add_bus_options(p, positive_float)
    p.set_defaults(time_scale=None)          # then ISG_HIL_TIME_SCALE, as `run --hcu-cmd` and the harness set it

    p.add_argument("--regen", default="reg3", choices=REGEN_MODES)
    p.add_argument("--variant", default="torquesplit", choices=list(VARIANTS))
    add_strategy_option(p)
    p.add_argument("--ecus", type=Path, default=None, help="calibration directory")
    p.add_argument("--fault-memory", default=None, metavar="PATH|none",
                   help="the DTC memory file, kept across starts (default $ISG_HIL_HCU_MEMORY, else "
                        "~/.local/state/isg-hil/hcu-fault-memory.json; none: RAM only)")

    p = sub.add_parser("trace", help="decode, inspect, plot, convert and compare traces")
    tsub = p.add_subparsers(dest="trace_command", required=True)
    q = tsub.add_parser("decode", help="the decoded signals of every frame (a listing, or CSV with --csv)")
    q.add_argument("file", type=Path)
    q.add_argument("--csv", type=Path, default=None, metavar="FILE", help="write time_s,message,signal,value rows")
    q.add_argument("--dbc", type=Path, default=None)
    q = tsub.add_parser("stats", help="per-message counts and periods against GenMsgCycleTime")
    q.add_argument("file", type=Path)
    q.add_argument("--dbc", type=Path, default=None)
    q.add_argument("--json", action="store_true", help="print JSON instead of a table")
    q = tsub.add_parser("plot", help="plot decoded signals over time")
    q.add_argument("file", type=Path)
    q.add_argument("signals", nargs="+", metavar="SIGNAL", help="DBC signal names")
    q.add_argument("--out", type=Path, default=None, help="figure file, .png or .svg (default: TRACE.png)")
    q.add_argument("--time-scale", type=positive_float, default=None, metavar="K",
                   help="time scale the trace was recorded at (default: its summary.json, else 1)")
    q.add_argument("--dbc", type=Path, default=None)
    q = tsub.add_parser("convert", help="convert between candump .log, .asc, .blf (and python-can's other formats)")
    q.add_argument("source", type=Path)
    q.add_argument("target", type=Path)
    q = tsub.add_parser("diff", help="compare two traces by decoded signals, with tolerances")
    q.add_argument("first", type=Path)
    q.add_argument("second", type=Path)
    q.add_argument("--dbc", type=Path, default=None)
    q.add_argument("--tol", type=_tolerance, action="append", default=[], metavar="SIGNAL=TOL",
                   help="tolerance of one signal in DBC units (default: exact for integers, two resolution steps)")
    q.add_argument("--allow", type=_share, default=0.0, metavar="SHARE", help="accepted share of mismatched frames")
    q.add_argument("--slack", type=positive_float, default=1.5, metavar="CYCLES", help="time slack (default 1.5 cycles)")
    q.add_argument("--skip", type=seconds, default=0.0, metavar="S", help="do not compare the first S seconds")
    q.add_argument("--time-scale", type=positive_float, default=None, metavar="K",
                   help="time scale of the recordings (default: the first trace's summary.json, else 1)")
    q.add_argument("--json", action="store_true", help="print the comparison as JSON")

    p = sub.add_parser("replay", help="feed a trace's plant-side frames to an HCU and compare its commands")
    p.add_argument("trace", type=Path, help="a recorded trace (candump -L, ASC, BLF, ...)")
    add_bus_options(p, positive_float)
    p.set_defaults(time_scale=None)      # default: the time scale in the trace's summary.json, else 1
    p.add_argument("--hcu-cmd", default=None, metavar="COMMAND", help="the HCU to replay to (default ours)")
    p.add_argument("--regen", default="reg3", choices=REGEN_MODES, help="our HCU's regeneration (default reg3)")
    p.add_argument("--variant", default="torquesplit", choices=list(VARIANTS))
    p.add_argument("--tol", type=_tolerance, action="append", default=[], metavar="SIGNAL=TOL",
                   help="tolerance of one command signal in DBC units (default: two resolution steps)")
    p.add_argument("--slack", type=positive_float, default=1.5, metavar="CYCLES",
                   help="time slack of a match in message cycles (default 1.5)")
    p.add_argument("--allow", type=_share, default=0.0, metavar="SHARE",
                   help="accept a signal with at most this share of mismatched frames (default 0)")
    p.add_argument("--skip", type=seconds, default=1.0, metavar="S", help="do not compare the first S seconds (default 1)")
    p.add_argument("--out", type=Path, default=None, help="where replay-hcu.log goes (default: next to the trace)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    return {"plant": cmd_plant, "run": cmd_run, "hcu": cmd_hcu, "trace": cmd_trace, "replay": cmd_replay}
