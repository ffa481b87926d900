"""The plant bench of a harness test: the plant process with a fault injector, and its remote control.

The bench runs in a process of its own (the plant's real-time loop must not share a GIL with the
test), started with `multiprocessing` and steered through a pipe: the test switches faults on and
off, the bench acknowledges each switch with the simulated time at which it took effect, and at the
end it returns its `summary.json` (with the `bus` section and the list of faults). The HCU under test
is ours (`isg-hil hcu`), any command (`--hcu-cmd`), or one already on the bus (`--hcu-external`).
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path

from isg_hil.shell.faults import Fault, FaultSchedule
from isg_hil.testing.scenarios import Scenario

START_MARGIN_S = 15.0    # wall seconds beyond the HCU wait for the bench process itself to come up


class BenchStartError(RuntimeError):
    """The bench or the HCU did not come up (one-line message)."""


@dataclass
class BenchParams:
    bus_config: dict
    dbc: Path | None
    ecus: Path | None
    scenario: Scenario
    time_scale: float
    out: Path
    hcu_wait_s: float = 30.0
    variant: str = "torquesplit"
    regen: str = "reg3"
    hcu_knowledge: str = "ours"     # what the driver assumes of the HCU under test (run_inputs.hcu_knowledge)
    plant_fmu: Path | None = None   # an FMU as the plant (fmu.plant_fmu), with its map file
    fmu_map: Path | None = None


# --- the bench process -------------------------------------------------------------------------
class _Control:
    """In the bench process: applies the scenario's scheduled faults and the test's commands."""

    def __init__(self, conn, bench, injector, scenario: Scenario):
        self.conn, self.bench, self.injector = conn, bench, injector
        self.schedule = FaultSchedule(injector, scenario.faults)         # scheduled faults (ids >= 1e6)
        self.announced = False

    def poll(self, t: float) -> None:
        bench, injector, conn = self.bench, self.injector, self.conn
        if bench.started_wall is not None and not self.announced:
            self.announced = True
            conn.send(("started", bench.started_wall))
        if bench.started_wall is not None:
            self.schedule.poll(t)
        while conn.poll():
            command, *rest = conn.recv()
            if command == "inject":
                fault_id, fault = rest
                try:
                    active = injector.on(fault_id, fault, t)
                except ValueError as exc:
                    conn.send(("refused", fault_id, str(exc)))
                else:
                    conn.send(("on", fault_id, active.on_s))
            elif command == "clear":
                active = injector.off(rest[0], t)
                conn.send(("off", rest[0], t if active is None else active.off_s,
                           None if active is None else active.affected))
            elif command == "stop":
                bench.stop.set()
        for active in injector.switched_off:
            conn.send(("off", active.fault_id, active.off_s, active.affected))
        injector.switched_off.clear()


def import_bench_modules() -> None:
    """Import what a bench process runs (the fork server does it once for all benches)."""
    import isg_hil.bus.selection  # noqa: F401
    import isg_hil.bus.trace  # noqa: F401
    import isg_hil.driver.scripted  # noqa: F401
    import isg_hil.fmu.plant_fmu  # noqa: F401
    import isg_hil.run_inputs  # noqa: F401
    import isg_hil.rundir  # noqa: F401
    import isg_hil.shell.plant  # noqa: F401


_CONTEXT = None


def bench_context():
    """The `multiprocessing` context of the bench processes: forked from a server that has imported
    `testing.bench_preload` once (the plant's modules and compiled model), so that a bench starts
    in milliseconds instead of as a new interpreter. `start_server` starts it early."""
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = multiprocessing.get_context("forkserver")
        _CONTEXT.set_forkserver_preload(["isg_hil.testing.bench_preload"])
    return _CONTEXT


def start_server() -> None:
    """Start the bench fork server now (it loads in the background while the session starts)."""
    from multiprocessing import forkserver

    bench_context()
    forkserver.ensure_running()


def _bench_main(conn, params: BenchParams) -> None:
    """Entry point of the bench process."""
    from isg_hil.bus.mf4 import defer

    defer()                               # the bench writes a candump trace, no MF4: python-can without asammdf
    from isg_hil import config
    from isg_hil.bus.codec import BusContract
    from isg_hil.bus.selection import open_bus
    from isg_hil.bus.trace import TraceWriter
    from isg_hil.driver.scripted import pedal_script
    from isg_hil.options import RunOptions
    from isg_hil.run_inputs import hcu_knowledge, seed_learning, write_learned_hcu
    from isg_hil.rundir import summary_of, write_run
    from isg_hil.shell.common import StopFlag
    from isg_hil.shell.plant import PlantProcess, RealtimeOptions
    from isg_hil.fmu.plant_fmu import open_plant_fmu
    from isg_hil.shell.faults import FaultInjector

    bus = trace = plant_fmu = None
    try:
        stop = StopFlag().install()
        contract = BusContract(params.dbc)
        cal = hcu_knowledge(config.load_calibration(params.ecus), params.hcu_knowledge)
        scenario = params.scenario
        opts = RunOptions(driver=scenario.driver, regen=params.regen, variant=params.variant,
                          soc_initial=scenario.soc)
        cycle = scenario.cycle(opts.cycle_s)
        params.out.mkdir(parents=True, exist_ok=True)
        bus = open_bus(params.bus_config)
        is_socketcan = params.bus_config["interface"] == "socketcan"
        trace = TraceWriter(params.out / "trace.log", channel=str(params.bus_config["channel"]) if is_socketcan else "can0")
        bench = PlantProcess(bus, params.bus_config, contract, cal, cycle, opts,
                             RealtimeOptions(time_scale=params.time_scale, hcu_wait_s=params.hcu_wait_s), trace, stop,
                             pedal_script(scenario.pedals, opts.cycle_s, len(cycle.speed_m_s)))
        seed_learning(cal, bench.state, params.hcu_knowledge)
        plant_fmu = open_plant_fmu(params.plant_fmu, params.fmu_map, opts.dt)
        if plant_fmu is not None:
            bench.plant_fmu = plant_fmu
            plant_fmu.sync(bench.records.state)
        injector = FaultInjector(contract, params.time_scale)
        bench.injector = injector
        control = _Control(conn, bench, injector, scenario)
        bench.on_cycle = control.poll
        result = bench.run()
        summary = summary_of(result, cal, scenario.name, 1, scenario=scenario.name,
                             completed=result.v.size == len(cycle.speed_m_s),
                             bus={**bench.bus_summary(), "hcu_knowledge": params.hcu_knowledge},
                             faults=injector.report())
        write_run(params.out, summary, result.timeseries)
        if cal.driver.learn.enabled:
            write_learned_hcu(params.out, cal, bench.state, f"harness scenario {scenario.name}")
        if bench.failure is not None:
            raise RuntimeError(bench.failure)
        conn.send(("done", summary))
    except Exception as exc:  # everything goes back to the test as one line; the trace is closed below
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        conn.send(("error", first))
    finally:
        if plant_fmu is not None:
            plant_fmu.close()
        if trace is not None:
            trace.close()
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                pass
        conn.close()


# --- the test's side ---------------------------------------------------------------------------
@dataclass
class FaultHandle:
    fault_id: int
    fault: Fault
    on_s: float
    off_s: float | None = None
    frames_affected: int | None = None


class BenchProcess:
    """The test's handle on a running bench: faults, simulated time, the final summary."""

    def __init__(self, params: BenchParams):
        self.params = params
        self.time_scale = params.time_scale
        context = bench_context()
        self.conn, child_conn = context.Pipe()
        self.process = context.Process(target=_bench_main, args=(child_conn, params), daemon=True,
                                       name=f"bench-{params.scenario.name}")
        self.process.start()
        child_conn.close()
        self.started_wall: float | None = None
        self.summary: dict | None = None
        self.error: str | None = None
        self.handles: dict[int, FaultHandle] = {}
        self._replies: list[tuple] = []
        self._next_id = 1

    # messages from the bench process
    def _pump(self, timeout: float) -> bool:
        """Read one message (waiting up to `timeout` s); False if none came."""
        try:
            if not self.conn.poll(timeout):
                return False
            message = self.conn.recv()
        except (EOFError, OSError):
            if self.summary is None and self.error is None:
                code = self.process.exitcode
                self.error = f"the bench process ended without a summary (exit code {code})"
            return False
        kind = message[0]
        if kind == "started":
            self.started_wall = message[1]
        elif kind == "done":
            self.summary = message[1]
        elif kind == "error":
            self.error = message[1]
        elif kind == "off" and message[1] in self.handles:
            handle = self.handles[message[1]]
            handle.off_s, handle.frames_affected = message[2], message[3]
            self._replies.append(message)
        else:
            self._replies.append(message)
        return True

    @property
    def finished(self) -> bool:
        return self.summary is not None or self.error is not None

    def wait_started(self, timeout_s: float, hcu_died=lambda: None) -> None:
        deadline = time.monotonic() + timeout_s
        while self.started_wall is None:
            if self.error:
                raise BenchStartError(f"bench: {self.error}")
            reason = hcu_died()
            if reason:
                raise BenchStartError(reason)
            if time.monotonic() > deadline:
                raise BenchStartError(f"the bench did not start within {timeout_s:g} s")
            self._pump(0.05)

    # simulated time
    def sim_time(self, wall: float) -> float:
        """Simulated time of wall-clock instant `wall` (time.time() scale)."""
        return (wall - self.started_wall) * self.time_scale

    def now(self) -> float:
        return self.sim_time(time.time())

    def sleep(self, sim_seconds: float) -> None:
        """Let `sim_seconds` of simulated time pass (while reading the bench's messages)."""
        end = time.monotonic() + sim_seconds / self.time_scale
        while (left := end - time.monotonic()) > 0 and not self.finished:
            self._pump(min(left, 0.05))
        if self.finished and (left := end - time.monotonic()) > 0:
            time.sleep(left)

    # faults
    def _request(self, message: tuple, reply_kinds: tuple[str, ...], fault_id: int, timeout_s: float = 10.0) -> tuple:
        self.conn.send(message)
        deadline = time.monotonic() + timeout_s
        while True:
            for reply in self._replies:
                if reply[0] in reply_kinds and reply[1] == fault_id:
                    self._replies.remove(reply)
                    return reply
            if self.finished:
                raise BenchStartError(f"the bench ended before it answered {message[0]} "
                                      f"({self.error or 'cycle finished'})")
            if time.monotonic() > deadline:
                raise BenchStartError(f"the bench did not answer {message[0]} within {timeout_s:g} s")
            self._pump(0.02)

    def inject(self, fault: Fault) -> FaultHandle:
        fault_id, self._next_id = self._next_id, self._next_id + 1
        reply = self._request(("inject", fault_id, fault), ("on", "refused"), fault_id)
        if reply[0] == "refused":
            raise ValueError(reply[2])
        handle = FaultHandle(fault_id, fault, reply[2])
        self.handles[fault_id] = handle
        return handle

    def clear(self, handle: FaultHandle) -> FaultHandle:
        if handle.off_s is None:
            self._request(("clear", handle.fault_id), ("off",), handle.fault_id)
        return handle

    # the end
    def wait_done(self, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        while not self.finished:
            if time.monotonic() > deadline:
                raise BenchStartError(f"the bench did not finish within {timeout_s:g} s")
            self._pump(0.1)
        if self.error:
            raise BenchStartError(f"bench: {self.error}")
        return self.summary

    def stop(self, timeout_s: float = 20.0) -> dict | None:
        """Stop the cycle early (or collect the summary of a finished one) and end the process."""
        if not self.finished and self.process.is_alive():
            try:
                self.conn.send(("stop",))
            except (OSError, BrokenPipeError):
                pass
            deadline = time.monotonic() + timeout_s
            while not self.finished and time.monotonic() < deadline and self.process.is_alive():
                self._pump(0.1)
            while self._pump(0.0):
                pass
        self.process.join(5)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        return self.summary
