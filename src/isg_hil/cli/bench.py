"""The plant side of a bus run, shared by `isg-hil plant` and `isg-hil run`: every input checked,
then the bus, the trace and the plant process brought up (`plant_session`); at the end the run
directory written and summarised (`finish`)."""

from __future__ import annotations

import os
import sys
from contextlib import ExitStack
from pathlib import Path

from isg_hil import sim
from isg_hil.bus.codec import BusContract
from isg_hil.bus.selection import open_bus
from isg_hil.bus.mf4 import is_mf4
from isg_hil.bus.trace import TraceWriter, convert_trace, mf4_support
from isg_hil.cli.common import say, warn, writes_mf4
from isg_hil.fmu.plant_fmu import open_plant_fmu
from isg_hil.realtime.loop import kept_time, missed_pct
from isg_hil.run_inputs import hcu_knowledge, prepare_run, seed_learning, write_learned_hcu
from isg_hil.rundir import print_summary, summary_of, write_run
from isg_hil.shell.common import ShellError, StopFlag
from isg_hil.shell.faults import FaultInjector, FaultSchedule, parse_fault_spec
from isg_hil.shell.overruns import explain_safe_states
from isg_hil.shell.plant import PlantProcess, RealtimeOptions
from isg_hil.shell.run import bring_up_bus


def plant_session(args, stack: ExitStack, port: int, on_bus=None):
    """Check every input, then bring up the bus and the trace; all are closed by `stack`. `on_bus(handle, out)`
    is called as soon as the bus is up, before the plant loads its model (an HCU started there loads
    its own meanwhile)."""
    contract = BusContract(args.dbc)
    cal, opts, cycle, out = prepare_run(args)
    cal = hcu_knowledge(cal, args.hcu_knowledge)
    if writes_mf4(args):
        mf4_support()                                 # before anything starts: one line, not a traceback at the end
    faults = [parse_fault_spec(text) for text in args.fault]
    for scheduled in faults:
        scheduled.fault.check(contract)               # one line now, not at the fault's time
    plant_fmu = open_plant_fmu(args.plant_fmu, args.fmu_map, opts.dt)     # before the bus: a bad FMU is one line
    if plant_fmu is not None:
        stack.callback(plant_fmu.close)
    stop = StopFlag().install()
    handle = bring_up_bus(stack, args.interface, args.channel, port, getattr(args, "hcu_via", "embedded"))
    if on_bus is not None:
        on_bus(handle, out)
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


def finish(args, plant: PlantProcess, result: sim.RunResult, out: Path, extra: dict) -> None:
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
        say(f"the driver's knowledge of the HCU: {write_learned_hcu(out, plant.cal, plant.state, 'on the bus')}")
    if args.mf4:
        _write_mf4(plant, out, result)
    print_summary(out, summary)
    if plant.failure is not None:
        raise ShellError(f"{plant.failure} (the run up to there and its trace are in {out})")
    if bus.get("loop") and not kept_time(bus["loop"]):
        warn(f"the plant did not keep {args.time_scale:g}x on this machine: {missed_pct(bus['loop']):.0f} % of its "
             f"wakes came a plant step or more late (worst {bus['loop']['jitter_us_max'] / 1e3:.0f} ms); its timeouts "
             "are the bench's, not the HCU's: run at a lower --time-scale")


def _write_mf4(plant: PlantProcess, out: Path, result: sim.RunResult) -> None:
    """trace.mf4 (unless the trace is one already) and timeseries.mf4 beside the run's other files."""
    plant.trace.close()                       # complete on disk (an .mf4 trace is written now)
    trace = plant.trace.path
    if not is_mf4(trace):
        convert_trace(trace, out / "trace.mf4", warn)
        trace = out / "trace.mf4"
    channels = mf4_support().timeseries_mf4(out / "timeseries.mf4", sim.TIMESERIES_COLUMNS, result.timeseries, trace,
                                            plant.contract.path, plant.started_wall, plant.realtime.time_scale)
    say(f"{trace} and {out / 'timeseries.mf4'} ({channels} channels)")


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
